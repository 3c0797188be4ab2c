//! The exhaustive search: depth first over the subtree under a prefix, with branch and bound
//! and an optional deadline, and the exact cost of one full plan.

use super::{Scratch, SearchTree};
use crate::plan::{Best, PlanError, SearchStats, N_MOVES};
use std::time::Instant;

/// Relative margin by which a lower bound must exceed the best cost before a subtree is skipped;
/// it covers the rounding differences between the bound and the leaf arithmetic (relative to
/// the cost, and at least this much absolutely, for costs near 0 such as −log det).
const PRUNE_MARGIN: f64 = 1e-10;

/// The least a lower bound must reach to skip a subtree whose best leaf must beat `cost`.
#[inline]
fn threshold(cost: f64) -> f64 {
    cost + PRUNE_MARGIN * cost.abs().max(1.0)
}

impl SearchTree {
    fn prune_here(&self, sc: &Scratch, d: usize, best: &Option<Best>) -> bool {
        if !self.branch_and_bound {
            return false;
        }
        let Some(b) = best else { return false };
        if !b.cost.is_finite() {
            return false;
        }
        let threshold = threshold(b.cost);
        if self.tangent_bound(sc, d) > threshold {
            return true;
        }
        // At the last level the 24 leaves cost about what this bound would; where the tangent
        // bounds apply, it is the weaker one.
        d + 1 < self.horizon && !self.uses_tangents() && self.bound_at(sc, d) > threshold
    }

    /// Search below depth `d`; false if `deadline` passed first.
    fn visit<'a>(
        &'a self,
        sc: &mut Scratch<'a>,
        d: usize,
        best: &mut Option<Best>,
        stats: &mut SearchStats,
        deadline: Option<Instant>,
    ) -> bool {
        if d + 1 == self.horizon {
            self.leaves(sc, 0..N_MOVES, best);
            stats.leaves += N_MOVES as u64;
            return true;
        }
        // Below depth T − 2 the near tangent, set up at the first child that needs it.
        let near =
            d + 2 == self.horizon && self.uses_near() && best.is_some_and(|b| b.cost.is_finite());
        sc.near.ready = None;
        for m in 0..N_MOVES as u8 {
            if deadline.is_some_and(|t| Instant::now() >= t) {
                return false;
            }
            let child = self.child(sc, d, m);
            if !self.allowed(sc, d, child) {
                continue;
            }
            if d == 0 && self.uses_tangents() {
                // The global bound alone may skip this first move; build its local bound only if
                // it does not.
                sc.tables[1] = None;
                if sc.tables[0].is_some() {
                    let lb = self.tangent_step(sc, 0, child);
                    if best.is_some_and(|b| lb > threshold(b.cost)) {
                        stats.subtrees_pruned += 1;
                        stats.leaves_skipped += self.leaves_under(1);
                        continue;
                    }
                }
                let local = self.local_tangent(m);
                sc.tables[1] = local;
                sc.lin[1][0] = local.map_or(0.0, |t| t.base);
            }
            let tables = sc.tables.iter().any(Option::is_some);
            if tables {
                // The tangent bounds need only the child's position: test before any matrix work.
                let lb = self.tangent_step(sc, d, child);
                if best.is_some_and(|b| lb > threshold(b.cost)) {
                    stats.subtrees_pruned += 1;
                    stats.leaves_skipped += self.leaves_under(d + 1);
                    continue;
                }
            }
            if let (true, Some(b)) = (near, best.as_ref()) {
                if sc.near.ready.is_none() {
                    sc.near.ready = Some(self.near_setup(sc, d));
                }
                if sc.near.ready == Some(true) && self.near_bound(sc, d, child) > threshold(b.cost)
                {
                    stats.subtrees_pruned += 1;
                    stats.leaves_skipped += self.leaves_under(d + 1);
                    continue;
                }
            }
            self.descend(sc, d, m);
            if !tables && self.prune_here(sc, d + 1, best) {
                stats.subtrees_pruned += 1;
                stats.leaves_skipped += self.leaves_under(d + 1);
                continue;
            }
            if !self.visit(sc, d + 1, best, stats, deadline) {
                return false;
            }
        }
        true
    }

    /// The best leaf of the subtree under `prefix`, or `None` if branch and bound showed that no
    /// leaf there beats `incumbent`. The incumbent only sharpens pruning; it is not returned.
    pub fn best_in_subtree(
        &self,
        prefix: &[u8],
        incumbent: Option<Best>,
    ) -> Result<(Option<Best>, SearchStats), PlanError> {
        let o = self.search_until(prefix, incumbent, None)?;
        Ok((o.best, o.stats))
    }

    /// [`SearchTree::best_in_subtree`] that stops at `deadline` (if any).
    pub fn search_until(
        &self,
        prefix: &[u8],
        incumbent: Option<Best>,
        deadline: Option<Instant>,
    ) -> Result<Outcome, PlanError> {
        self.check_prefix(prefix)?;
        let mut sc = self.scratch();
        let mut stats = SearchStats::default();
        let mut best = incumbent;
        let mut finished = true;
        let full = prefix.len() == self.horizon;
        let walk = if full { prefix.len() - 1 } else { prefix.len() };
        if self.uses_tangents() {
            let global = incumbent.as_ref().and_then(|i| self.global_tangent(i));
            self.set_tangents(&mut sc, global, prefix.first().copied());
        }
        for (d, &m) in prefix[..walk].iter().enumerate() {
            if !self.allowed(&sc, d, self.child(&sc, d, m)) {
                // Every leaf under an infeasible prefix is infeasible.
                return Ok(Outcome {
                    best: None,
                    stats,
                    finished: true,
                });
            }
            self.walk(&mut sc, d, m);
        }
        if full {
            let m = prefix[walk] as usize;
            self.leaves(&mut sc, m..m + 1, &mut best);
            stats.leaves += 1;
        } else if walk > 0 && self.prune_here(&sc, walk, &best) {
            stats.subtrees_pruned += 1;
            stats.leaves_skipped += self.leaves_under(walk);
        } else {
            finished = self.visit(&mut sc, walk, &mut best, &mut stats, deadline);
        }
        // Report only a leaf found here (one that beat the incumbent).
        let found = match (best, incumbent) {
            (Some(b), Some(i)) if b == i => None,
            (b, _) => b,
        };
        Ok(Outcome {
            best: found,
            stats,
            finished,
        })
    }

    /// Apply move `m` at depth `d` to the matrices and to the tangent bounds' terms.
    pub(super) fn walk(&self, sc: &mut Scratch, d: usize, m: u8) {
        let child = self.child(sc, d, m);
        self.tangent_step(sc, d, child);
        self.descend(sc, d, m);
    }

    /// Cost of a full plan, evaluated exactly as the search evaluates that leaf.
    pub fn plan_cost(&self, moves: &[u8]) -> Result<f64, PlanError> {
        if moves.len() != self.horizon {
            return Err(PlanError::Prefix(moves.to_vec(), self.horizon));
        }
        let (b, _) = self.best_in_subtree(moves, None)?;
        Ok(b.map_or(f64::INFINITY, |b| b.cost))
    }
}

/// What one subtree search produced.
#[derive(Debug, Clone, Copy)]
pub struct Outcome {
    /// Best leaf found that beats the incumbent.
    pub best: Option<Best>,
    /// Search counts.
    pub stats: SearchStats,
    /// False if the deadline stopped the search before the subtree was covered.
    pub finished: bool,
}
