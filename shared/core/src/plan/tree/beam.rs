//! Beam search over the tree, and the partial plans it keeps ([`Kept`]).

use super::{Scratch, SearchTree};
use crate::packed::Packed;
use crate::plan::{Best, PlanError, SearchStats, N_MOVES};

impl SearchTree {
    /// Beam search: at each stage expand every kept partial plan by all 24 moves, score each by
    /// the cost of the partial plan, keep the `beam` best; the last stage scores full plans exactly
    /// as the exhaustive search does, so a beam of 24^(T−1) reproduces `dp` bit for bit.
    pub fn beam_search(&self, beam: usize) -> Result<(Best, SearchStats), PlanError> {
        if beam == 0 {
            return Err(PlanError::Beam(beam));
        }
        let nodes = self.nodes;
        let t = self.horizon;
        let mut stats = SearchStats::default();
        let mut sc = self.scratch();
        let root = Kept {
            cost: 0.0,
            moves: Vec::new(),
            pos: vec![0],
            sums: self.base.clone(),
            invs: sc.invs[..nodes].to_vec(),
            logdets: sc.logdets[..nodes].to_vec(),
        };
        let mut kept = vec![root];
        for stage in 0..t - 1 {
            let mut cands: Vec<Kept> = Vec::with_capacity(kept.len() * N_MOVES);
            for k in &kept {
                k.load(&mut sc, stage, nodes);
                for m in 0..N_MOVES as u8 {
                    if !self.allowed(&sc, stage, self.child(&sc, stage, m)) {
                        continue;
                    }
                    self.descend(&mut sc, stage, m);
                    let mut moves = k.moves.clone();
                    moves.push(m);
                    cands.push(Kept::store(
                        &sc,
                        stage + 1,
                        nodes,
                        self.cost_at(&sc, stage + 1),
                        moves,
                    ));
                }
            }
            stats.leaves += cands.len() as u64;
            cands.sort_by(|a, b| {
                a.cost
                    .total_cmp(&b.cost)
                    .then_with(|| a.moves.cmp(&b.moves))
            });
            cands.truncate(beam);
            kept = cands;
        }
        let mut best: Option<Best> = None;
        for k in &kept {
            k.load(&mut sc, t - 1, nodes);
            for (d, &m) in k.moves.iter().enumerate() {
                sc.path[d] = m;
            }
            self.leaves(&mut sc, 0..N_MOVES, &mut best);
            stats.leaves += N_MOVES as u64;
        }
        best.map(|b| (b, stats)).ok_or_else(|| {
            PlanError::Infeasible("every sequence of moves leaves the flight envelope".into())
        })
    }
}

/// A partial plan kept by the beam search, with its state at its depth.
struct Kept {
    cost: f64,
    moves: Vec<u8>,
    /// The path's positions, depth 0 to the plan's depth.
    pos: Vec<u32>,
    sums: Vec<Packed>,
    invs: Vec<Packed>,
    logdets: Vec<f64>,
}

impl Kept {
    fn store(sc: &Scratch, d: usize, nodes: usize, cost: f64, moves: Vec<u8>) -> Self {
        let r = d * nodes..(d + 1) * nodes;
        Self {
            cost,
            moves,
            pos: sc.pos[..=d].to_vec(),
            sums: sc.sums[r.clone()].to_vec(),
            invs: sc.invs[r.clone()].to_vec(),
            logdets: sc.logdets[r].to_vec(),
        }
    }

    fn load(&self, sc: &mut Scratch, d: usize, nodes: usize) {
        let r = d * nodes..(d + 1) * nodes;
        sc.sums[r.clone()].copy_from_slice(&self.sums);
        sc.invs[r.clone()].copy_from_slice(&self.invs);
        sc.logdets[r].copy_from_slice(&self.logdets);
        sc.pos[..=d].copy_from_slice(&self.pos);
    }
}
