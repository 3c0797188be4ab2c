//! The per-step search tree behind every planner.
//!
//! [`SearchTree::new`] caches, for every position reachable within the horizon, the scaled
//! gradient h = g/σ of every node and its outer product h hᵀ, and a table of the 24 children of
//! each position. The exhaustive search walks the tree depth first and carries, per node, the
//! information sum S and (on the fast path) its inverse B = S⁻¹, updated move by move with
//! Sherman–Morrison. The 24 leaves under a last-level node cost, per node, y = B h, u = hᵀy and
//! v = yᵀy: tr((S + w h hᵀ)⁻¹) = tr B − w v / (1 + w u). Those are computed for all 24 siblings
//! at once in a loop the compiler vectorises.
//!
//! The fast path needs every base block positive definite (the prior makes it so). Without it,
//! and for the E-optimal criterion, the generic path factorises each last-level node's blocks
//! instead. Both paths fall back to a direct factorisation wherever an update would cancel.
//!
//! A tree may hold the moves of several agents, one after the other (a joint team search): depth
//! d moves agent d / T, agent a's moves start from its own position, and every leaf is a team
//! plan whose information is the shared one plus every agent's planned measurements. One agent
//! is the usual single-agent tree. Moves that leave the flight envelope (or come closer than the
//! separation to another agent at the same step) are never descended into and never scored, so
//! every planner minimises over the feasible sequences only.
//!
//! Branch and bound skips a subtree only when a valid lower bound on its best leaf is above the
//! best leaf found so far, so every search stays exact. From T = 4 the bound is the tangent plane
//! of the convex cost (see [`Tangent`]), tested per node before any matrix work; below that it is
//! the dominating-matrix bound (see [`dominating_matrix`]). Each leaf parent is also tested
//! against the tangent plane of its depth-(T − 2) node's own neighbourhood (see [`Near`]). Every leaf's
//! cost is computed by the same arithmetic whatever part of the tree a search covers, so
//! splitting the search (threads, processes) cannot change the result.

mod beam;
mod bound;
mod exhaustive;
mod kernel;
mod lattice;

pub use exhaustive::Outcome;

use super::{Method, PlanError, PlanProblem, MAX_DEPTH, MAX_HORIZON, N_MOVES};
use crate::fisher::Criterion;
use crate::isa::Isa;
use crate::model::PARAMS;
use crate::packed::{self, Packed};
use bound::{dominating_matrix, Near, Tangent};
use lattice::{gather, lattice, Kids};
use nalgebra::Vector3;
use std::sync::OnceLock;

/// Most memory the precomputed leaf layout may take (bytes).
const LEAF_LAYOUT_LIMIT: usize = 256 << 20;

/// How a leaf is scored.
#[derive(Debug, Clone, Copy, PartialEq)]
enum LeafCost {
    Trace,
    Penalised(f64),
    LogDet,
    MaxEig,
}

/// The per-step search tree: gradient cache, child table, weights and base information.
#[derive(Debug, Clone)]
pub struct SearchTree {
    /// Moves per agent (the planner's horizon T).
    steps: usize,
    /// Total depth: agents × steps.
    horizon: usize,
    /// Positions of one agent's lattice: position a · npos + p is point p of agent a's.
    npos: usize,
    nodes: usize,
    /// Weight of the move that reaches depth d: λ^i for the agent's i-th move.
    weights: [f64; MAX_DEPTH + 1],
    leaf_cost: LeafCost,
    /// S_0 per node.
    base: Vec<Packed>,
    /// B_0 = S_0⁻¹ and log det S_0 per node when the fast path applies.
    fast: Option<(Vec<Packed>, Vec<f64>)>,
    /// h per (position, node).
    grad: Vec<[f64; PARAMS]>,
    /// Children per position (24 each); `u32::MAX` for positions at the last level only.
    children: Vec<u32>,
    /// The 24 children's h of every last-level parent, laid out for the leaf kernel (one [`Kids`]
    /// per node), made on the parent's first visit; empty when the layout of every parent could
    /// pass [`LEAF_LAYOUT_LIMIT`] (then gathered on every visit).
    leaf_kids: Vec<OnceLock<Box<[Kids]>>>,
    /// Slot in `leaf_kids` and `leaf_mask` per position (`u32::MAX` if not a last-level parent).
    leaf_slot: Vec<u32>,
    /// Per last-level parent, bit c set if its child c is feasible; empty when every leaf is
    /// (unconstrained) or when feasibility depends on the path (a separation between agents).
    leaf_mask: Vec<u32>,
    /// Per position, the mean of h hᵀ over its 24 children, per node (made on first use; see
    /// [`Near`]).
    spread: Vec<OnceLock<Box<[Packed]>>>,
    /// 1/σ_j: the K-component of every h_j, since ∂μ/∂K = 1.
    inv_sd: Vec<f64>,
    /// `shift[d · nodes + j]`: W_d,j = Σ over the moves after depth d of w · C, C ⪰ h hᵀ for
    /// every h node j can have at that move (see [`dominating_matrix`]): the most information
    /// the rest of any path below depth d can add to the node.
    /// Made on first use: only the dominating-matrix bound reads it.
    shift: OnceLock<Vec<Packed>>,
    branch_and_bound: bool,
    /// Tangent-plane bound whose tangent point is the first incumbent a search was given.
    global: OnceLock<Option<Tangent>>,
    /// Per first move, the tangent-plane bound at the leaf of that move's greedy continuation.
    local: Vec<OnceLock<Option<Tangent>>>,
    /// Per position: inside the flight envelope.
    feasible: Vec<bool>,
    /// True if some move can be infeasible: every move is then checked.
    constrained: bool,
    /// Least distance between agents at the same step (0: none).
    separation: f64,
    /// Per position, where it is (only with a separation).
    points: Vec<Vector3<f64>>,
    /// Where other agents will be at each of the agent's steps (see [`PlanProblem::keep_away`]).
    keep_away: Vec<Vec<Vector3<f64>>>,
    /// The instructions the leaf kernel and the moves down the tree run with.
    isa: Isa,
}

/// One search's working memory, allocated once per search: per depth and node the information
/// sum, its inverse and log det; the current path; the gathered children of a leaf parent.
struct Scratch<'a> {
    /// The tangent bounds in use (global, and local to the current first move) and, per bound
    /// and depth, the linear term ⟨G, S_d⟩ of the current path.
    tables: [Option<&'a Tangent>; 2],
    lin: [[f64; MAX_DEPTH + 1]; 2],
    sums: Vec<Packed>,
    invs: Vec<Packed>,
    logdets: Vec<f64>,
    path: [u8; MAX_DEPTH],
    pos: [u32; MAX_DEPTH + 1],
    /// The gathered children of one parent when `leaf_kids` is not precomputed.
    kids: Vec<Kids>,
    /// The near tangent of the current node at depth T − 2.
    near: Near,
}

impl SearchTree {
    /// Build the tree for a problem with horizon `horizon` (greedy uses 1).
    pub fn new(problem: &PlanProblem, horizon: usize) -> Result<Self, PlanError> {
        Self::build(problem, &[problem.position], horizon)
    }

    /// The joint tree of a team: `problems[a]` is agent a's problem on the shared information
    /// (the same nodes, settings and envelope; only the positions differ), each agent plans
    /// `steps` moves, agent 0's first. Its leaves are team plans in the lexicographic order of
    /// their concatenated moves.
    pub fn team(problems: &[PlanProblem], steps: usize) -> Result<Self, PlanError> {
        let first = problems.first().ok_or(PlanError::NoNodes)?;
        let starts: Vec<Vector3<f64>> = problems.iter().map(|p| p.position).collect();
        Self::build(first, &starts, steps)
    }

    fn build(
        problem: &PlanProblem,
        starts: &[Vector3<f64>],
        steps: usize,
    ) -> Result<Self, PlanError> {
        let s = &problem.settings;
        if steps == 0 || steps > MAX_HORIZON {
            return Err(PlanError::Horizon(steps));
        }
        let agents = starts.len();
        let horizon = agents * steps;
        if horizon > MAX_DEPTH {
            return Err(PlanError::TooDeep {
                agents,
                horizon: steps,
            });
        }
        if problem.nodes.is_empty() {
            return Err(PlanError::NoNodes);
        }
        if !(s.discount > 0.0 && s.discount <= 1.0) {
            return Err(PlanError::Discount(s.discount));
        }
        let mut own = [0.0; MAX_HORIZON + 1];
        let mut w = 1.0;
        for wd in own.iter_mut().take(steps + 1).skip(1) {
            w *= s.discount;
            *wd = w;
        }
        let mut weights = [0.0; MAX_DEPTH + 1];
        for (d, wd) in weights.iter_mut().enumerate().take(horizon + 1).skip(1) {
            *wd = own[(d - 1) % steps + 1];
        }
        let leaf_cost = match (s.method, s.criterion) {
            (Method::DpS, _) => LeafCost::Penalised(s.beta.powi((problem.step + steps) as i32)),
            (_, Criterion::AOptimal) => LeafCost::Trace,
            (_, Criterion::DOptimal) => LeafCost::LogDet,
            (_, Criterion::EOptimal) => LeafCost::MaxEig,
        };
        let (keys, local_children, local_parents) =
            lattice(steps).ok_or(PlanError::Horizon(steps))?;
        let npos = keys.len();
        // Agent a's lattice point p is position a · npos + p.
        let mut children = Vec::with_capacity(agents * local_children.len());
        for a in 0..agents {
            let offset = (a * npos) as u32;
            children.extend(
                local_children
                    .iter()
                    .map(|&c| if c == u32::MAX { c } else { c + offset }),
            );
        }
        let last = ((agents - 1) * npos) as u32;
        let parents: Vec<u32> = local_parents.iter().map(|&p| p + last).collect();
        let points: Vec<Vector3<f64>> = starts
            .iter()
            .flat_map(|&x0| {
                keys.iter()
                    .map(move |key| x0 + problem.moves.displacement(key))
            })
            .collect();
        let envelope = &problem.envelope;
        let feasible: Vec<bool> = points.iter().map(|x| envelope.contains(x)).collect();
        let separation = envelope.separation.max(0.0);
        let separated =
            separation > 0.0 && (agents > 1 || problem.keep_away.iter().any(|k| !k.is_empty()));
        let constrained = separated || feasible.iter().any(|&f| !f);

        let m = problem.nodes.len();
        let mut grad = Vec::with_capacity(points.len() * m);
        for x in &points {
            for node in &problem.nodes {
                let g = node.params.gradient(x);
                let sd = node.noise_var.sqrt();
                let h = [g[0] / sd, g[1] / sd, g[2] / sd, g[3] / sd, g[4] / sd];
                grad.push(h);
            }
        }
        let base: Vec<Packed> = problem
            .nodes
            .iter()
            .map(|n| {
                let mut rows = [[0.0; PARAMS]; PARAMS];
                for (a, row) in rows.iter_mut().enumerate() {
                    for (b, v) in row.iter_mut().enumerate() {
                        *v = 0.5 * (n.information[(a, b)] + n.information[(b, a)]);
                    }
                }
                packed::pack(&rows)
            })
            .collect();
        let inv_sd: Vec<f64> = problem
            .nodes
            .iter()
            .map(|n| 1.0 / n.noise_var.sqrt())
            .collect();
        // A search visits each leaf parent it does not prune many times (once per path to it):
        // the first visit lays out its children for the leaf kernel, the others read them.
        let mut leaf_slot = vec![u32::MAX; points.len()];
        for (slot, &p) in parents.iter().enumerate() {
            leaf_slot[p as usize] = slot as u32;
        }
        let leaf_kids = if parents.len() * m * std::mem::size_of::<Kids>() <= LEAF_LAYOUT_LIMIT {
            (0..parents.len()).map(|_| OnceLock::new()).collect()
        } else {
            Vec::new()
        };
        // Without a separation a leaf is feasible when its position is: one mask per parent.
        let leaf_mask = if constrained && !separated {
            parents
                .iter()
                .map(|&p| {
                    let kids = &children[p as usize * N_MOVES..(p as usize + 1) * N_MOVES];
                    kids.iter()
                        .enumerate()
                        .filter(|&(_, &c)| feasible[c as usize])
                        .fold(0u32, |mask, (i, _)| mask | 1 << i)
                })
                .collect()
        } else {
            Vec::new()
        };
        let fast = if leaf_cost == LeafCost::MaxEig {
            None
        } else {
            base.iter()
                .map(|b| Some((packed::inverse(b)?, packed::log_det(b, 0.0)?)))
                .collect::<Option<Vec<_>>>()
                .map(|v| v.into_iter().unzip())
        };
        Ok(Self {
            steps,
            horizon,
            npos,
            nodes: m,
            weights,
            leaf_cost,
            base,
            fast,
            grad,
            children,
            leaf_kids,
            leaf_slot,
            leaf_mask,
            spread: (0..points.len()).map(|_| OnceLock::new()).collect(),
            inv_sd,
            shift: OnceLock::new(),
            branch_and_bound: s.branch_and_bound,
            global: OnceLock::new(),
            local: (0..N_MOVES).map(|_| OnceLock::new()).collect(),
            feasible,
            constrained,
            separation: if separated { separation } else { 0.0 },
            points: if separated { points } else { Vec::new() },
            keep_away: problem.keep_away.clone(),
            isa: Isa::detect(),
        })
    }

    /// W_d,j per depth and node (see the field `shift`), made on first use.
    pub(super) fn shift(&self) -> &[Packed] {
        self.shift.get_or_init(|| {
            let (steps, horizon, npos, m) = (self.steps, self.horizon, self.npos, self.nodes);
            // Per agent and move, the positions the move can reach: tier i of the lattice.
            let mut tiers: Vec<Vec<u32>> = vec![vec![0]];
            for i in 1..=steps {
                let mut seen = vec![false; npos];
                let mut next = Vec::new();
                for &p in &tiers[i - 1] {
                    for &c in &self.children[p as usize * N_MOVES..(p as usize + 1) * N_MOVES] {
                        if !seen[c as usize] {
                            seen[c as usize] = true;
                            next.push(c);
                        }
                    }
                }
                tiers.push(next);
            }
            // C per (move of the tree, node), then their weighted sums over the moves after each
            // depth.
            let moves_c: Vec<Vec<Packed>> = (1..=horizon)
                .map(|d| {
                    let (agent, i) = ((d - 1) / steps, (d - 1) % steps + 1);
                    let offset = agent * npos;
                    self.base
                        .iter()
                        .enumerate()
                        .map(|(j, b)| {
                            let hs: Vec<&[f64; PARAMS]> = tiers[i]
                                .iter()
                                .map(|&p| &self.grad[(offset + p as usize) * m + j])
                                .collect();
                            dominating_matrix(|| hs.iter().copied(), b)
                        })
                        .collect()
                })
                .collect();
            let mut shift = vec![[0.0; 16]; (horizon + 1) * m];
            for d in (0..horizon).rev() {
                for j in 0..m {
                    let mut w = shift[(d + 1) * m + j];
                    packed::add_scaled(&mut w, &moves_c[d][j], self.weights[d + 1]);
                    shift[d * m + j] = w;
                }
            }
            shift
        })
    }

    /// The depth of the tree: the moves of a leaf (T for one agent, agents × T for a team).
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Moves per agent.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Agents whose moves the tree holds.
    pub fn agents(&self) -> usize {
        self.horizon / self.steps
    }

    /// The position whose children the move at depth `d` chooses among: the mover's position,
    /// or its start when depth `d` begins an agent's moves.
    #[inline]
    fn parent(&self, sc: &Scratch, d: usize) -> usize {
        if d % self.steps == 0 {
            d / self.steps * self.npos
        } else {
            sc.pos[d] as usize
        }
    }

    /// The position move `m` at depth `d` of the current path reaches.
    #[inline]
    fn child(&self, sc: &Scratch, d: usize, m: u8) -> usize {
        self.children[self.parent(sc, d) * N_MOVES + m as usize] as usize
    }

    /// True if the move at depth `d` of the current path to position `child` is feasible: inside
    /// the envelope, and apart from every other agent at that step (the fixed others, and the
    /// agents planned before this one in the current path).
    #[inline]
    fn allowed(&self, sc: &Scratch, d: usize, child: usize) -> bool {
        if !self.constrained {
            return true;
        }
        if !self.feasible[child] {
            return false;
        }
        if self.separation > 0.0 {
            let i = d % self.steps;
            let x = &self.points[child];
            let near = |o: &Vector3<f64>| (x - o).norm() < self.separation;
            if self.keep_away.get(i).is_some_and(|o| o.iter().any(near)) {
                return false;
            }
            for b in 0..d / self.steps {
                if near(&self.points[sc.pos[b * self.steps + i + 1] as usize]) {
                    return false;
                }
            }
        }
        true
    }

    /// True if first move `m` is feasible.
    pub fn first_move_allowed(&self, m: u8) -> bool {
        let sc = self.scratch();
        (m as usize) < N_MOVES && self.allowed(&sc, 0, self.child(&sc, 0, m))
    }

    /// Number of distinct positions cached.
    pub fn positions(&self) -> usize {
        self.children.len() / N_MOVES
    }

    /// True when the search runs on the Sherman–Morrison fast path.
    pub fn is_fast(&self) -> bool {
        self.fast.is_some()
    }

    /// The same tree with its arithmetic run with `isa` (which gives the same bits, at another
    /// speed; see [`crate::isa`]).
    pub fn with_isa(mut self, isa: Isa) -> Self {
        self.isa = isa;
        self
    }

    /// The instructions the search runs with.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// The same tree with branch and bound switched on or off.
    pub fn with_branch_and_bound(mut self, on: bool) -> Self {
        self.branch_and_bound = on;
        self
    }

    /// Number of leaves of the subtree under a prefix of `len` moves.
    pub fn leaves_under(&self, len: usize) -> u64 {
        (N_MOVES as u64).pow((self.horizon - len.min(self.horizon)) as u32)
    }

    /// The 24 children's h of leaf parent `parent`, per node: laid out on its first visit, or
    /// gathered into `kids` where there is no layout.
    fn kids_of<'s>(&'s self, kids: &'s mut [Kids], parent: usize) -> &'s [Kids] {
        let m = self.nodes;
        let gathered = |j| gather(&self.children, &self.grad, m, parent, j);
        let slot = self.leaf_slot.get(parent).copied().unwrap_or(u32::MAX);
        match self.leaf_kids.get(slot as usize) {
            Some(cell) => cell.get_or_init(|| (0..m).map(gathered).collect()),
            None => {
                for (j, k) in kids.iter_mut().enumerate() {
                    *k = gathered(j);
                }
                kids
            }
        }
    }

    fn scratch(&self) -> Scratch<'_> {
        let m = self.nodes;
        let per_depth = (self.horizon + 1) * m;
        let mut sc = Scratch {
            tables: [None; 2],
            lin: [[0.0; MAX_DEPTH + 1]; 2],
            sums: vec![[0.0; 16]; per_depth],
            invs: vec![[0.0; 16]; per_depth],
            logdets: vec![0.0; per_depth],
            path: [0; MAX_DEPTH],
            pos: [0; MAX_DEPTH + 1],
            kids: vec![[[0.0; N_MOVES]; 4]; m],
            near: Near::new(m),
        };
        sc.sums[..m].copy_from_slice(&self.base);
        if let Some((inv, ld)) = &self.fast {
            sc.invs[..m].copy_from_slice(inv);
            sc.logdets[..m].copy_from_slice(ld);
        }
        sc
    }

    fn check_prefix(&self, prefix: &[u8]) -> Result<(), PlanError> {
        if prefix.len() > self.horizon || prefix.iter().any(|&m| m as usize >= N_MOVES) {
            return Err(PlanError::Prefix(prefix.to_vec(), self.horizon));
        }
        Ok(())
    }
}
