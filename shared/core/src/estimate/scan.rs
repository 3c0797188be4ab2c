//! The start scan's sums, kept up to date one measurement at a time (docs/architecture.md, the
//! estimator; issue 28).
//!
//! At a scan point s the objective with γ and K projected out needs only the count and five sums
//! over the node's measurements ([`kernel::linear_sums`]): Σ L, Σ L², Σ r⁰, Σ L r⁰ and Σ (r⁰)²,
//! with L = log10 ‖x_i − s‖ and r⁰ = y_i − (K₀ − γ₀ L) at the scan's fixed reference (γ₀, K₀),
//! the box centre's. None of them depends on σ² (the weight 1/σ² multiplies them where the
//! objective is evaluated, [`super::Problem::projected_from`]), on the prior or on the box's
//! clamp of (γ, K): those enter only there, as they do in the direct evaluation. So each node
//! keeps the five sums at each of the [`SCAN_CELLS`] points, a new measurement adds to them in
//! O(points), and the scan's value at a point costs O(1) whatever the number of measurements.
//!
//! The sums are compensated (Knuth's two-sum, the rounding error of every addition carried in a
//! second number), so that they stay as accurate over a mission without end as the direct
//! evaluation's lane sums are over one step's measurements.

use super::kernel::{self, Positions};
use super::{Bounds, Problem, SCAN_CELLS, SCAN_CELLS_XY, SCAN_CELLS_Z};
use nalgebra::{Vector3, Vector5};

/// The grid's dimensions, x fastest.
const DIMS: [usize; 3] = [SCAN_CELLS_XY, SCAN_CELLS_XY, SCAN_CELLS_Z];

/// Grid coordinates of cell `c`.
pub(crate) fn coords(c: usize) -> [usize; 3] {
    [c % DIMS[0], c / DIMS[0] % DIMS[1], c / (DIMS[0] * DIMS[1])]
}

/// The θ the scan evaluates cell `c` at: the box centre with its position at the grid point
/// (the grid includes the box's faces).
pub(crate) fn cell_point(bounds: &Bounds, c: usize) -> Vector5<f64> {
    let mut theta = bounds.centre();
    for (a, (&i, &n)) in coords(c).iter().zip(&DIMS).enumerate() {
        let v = if n > 1 {
            i as f64 / (n - 1) as f64
        } else {
            0.5
        };
        theta[2 + a] = bounds.lo[2 + a] + v * (bounds.hi[2 + a] - bounds.lo[2 + a]);
    }
    theta
}

/// Running sums, one per cell, each with the rounding error of its additions.
#[derive(Debug, Clone, PartialEq)]
struct Compensated {
    sum: Vec<f64>,
    error: Vec<f64>,
}

impl Compensated {
    fn zeros(n: usize) -> Self {
        Self {
            sum: vec![0.0; n],
            error: vec![0.0; n],
        }
    }

    fn get(&self, c: usize) -> f64 {
        self.sum[c] + self.error[c]
    }
}

/// Add x to the sum s with error e: Knuth's two-sum, without branches so that the loop over the
/// cells vectorises.
#[inline(always)]
fn two_sum(s: &mut f64, e: &mut f64, x: f64) {
    let t = *s + x;
    let z = t - *s;
    *e += (*s - (t - z)) + (x - z);
    *s = t;
}

/// One node's sums at every cell.
#[derive(Debug, Clone, PartialEq)]
struct NodeSums {
    /// Measurements added.
    count: usize,
    /// Σ L, Σ L², Σ r⁰, Σ L r⁰, Σ (r⁰)².
    sums: [Compensated; 5],
}

impl NodeSums {
    fn new() -> Self {
        Self {
            count: 0,
            sums: std::array::from_fn(|_| Compensated::zeros(SCAN_CELLS)),
        }
    }

    /// Add one measurement `y`, whose L at every cell is `logs`.
    fn add(&mut self, logs: &[f64], y: f64, gamma0: f64, k0: f64) {
        let [l, ll, r, lr, rr] = &mut self.sums;
        let n = SCAN_CELLS;
        let (logs, l, ll, r, lr, rr) = (
            &logs[..n],
            (&mut l.sum[..n], &mut l.error[..n]),
            (&mut ll.sum[..n], &mut ll.error[..n]),
            (&mut r.sum[..n], &mut r.error[..n]),
            (&mut lr.sum[..n], &mut lr.error[..n]),
            (&mut rr.sum[..n], &mut rr.error[..n]),
        );
        for c in 0..n {
            let lc = logs[c];
            // r⁰ as kernel::linear_sums writes it.
            let rc = y - (k0 - gamma0 * lc);
            two_sum(&mut l.0[c], &mut l.1[c], lc);
            two_sum(&mut ll.0[c], &mut ll.1[c], lc * lc);
            two_sum(&mut r.0[c], &mut r.1[c], rc);
            two_sum(&mut lr.0[c], &mut lr.1[c], lc * rc);
            two_sum(&mut rr.0[c], &mut rr.1[c], rc * rc);
        }
        self.count += 1;
    }
}

/// The start scan's sums of every node of an estimator with one box.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ScanSums {
    bounds: Bounds,
    /// The cells' positions.
    points: Positions,
    nodes: Vec<NodeSums>,
    /// Measurements that the estimator has dropped after adding them (the fixed-lag mode):
    /// `positions[i]` of [`ScanSums::absorb`] is measurement `dropped + i`.
    dropped: usize,
    /// L at every cell of the measurement being added.
    logs: Vec<f64>,
}

impl ScanSums {
    /// No measurements yet, for `nodes` nodes in `bounds`.
    pub fn new(bounds: &Bounds, nodes: usize) -> Self {
        let mut points = Positions::new();
        for c in 0..SCAN_CELLS {
            let t = cell_point(bounds, c);
            points.push(&Vector3::new(t[2], t[3], t[4]));
        }
        Self {
            bounds: *bounds,
            points,
            nodes: (0..nodes).map(|_| NodeSums::new()).collect(),
            dropped: 0,
            logs: vec![0.0; SCAN_CELLS],
        }
    }

    /// Take in the measurements not yet added: node j's i-th, (positions[i], rss[j][i]), for
    /// every i below min(positions, rss[j]) — the measurements that [`kernel::linear_sums`]
    /// sums — after the dropped ones ([`ScanSums::dropped`]). O(points) a measurement; the
    /// logarithms of a position are taken once for all nodes.
    pub fn absorb<R: AsRef<[f64]>>(&mut self, positions: &Positions, rss: &[R]) {
        let d = self.dropped;
        let limit = |j: usize| {
            rss.get(j)
                .map_or(0, |r| d + positions.len().min(r.as_ref().len()))
        };
        let first = self.nodes.iter().map(|n| n.count).min().unwrap_or(0);
        let last = (0..self.nodes.len()).map(limit).max().unwrap_or(0);
        let centre = self.bounds.centre();
        let (gamma0, k0) = (centre[0], centre[1]);
        for i in first..last {
            let mut logs_done = false;
            for (j, node) in self.nodes.iter_mut().enumerate() {
                if node.count != i || i >= limit(j) {
                    continue;
                }
                if !logs_done {
                    kernel::log_distances(&self.points, &positions.get(i - d), &mut self.logs);
                    logs_done = true;
                }
                node.add(&self.logs, rss[j].as_ref()[i - d], gamma0, k0);
            }
        }
    }

    /// The estimator drops its first `k` measurements, all of them already added: the sums keep
    /// them (what they hold costs nothing to keep), and the next [`ScanSums::absorb`] is given
    /// the measurements after them.
    pub fn dropped(&mut self, k: usize) {
        debug_assert!(self.nodes.iter().all(|n| n.count >= self.dropped + k));
        self.dropped += k;
    }

    /// The number of measurements of node `j` in the sums.
    #[cfg(test)]
    pub fn count(&self, j: usize) -> usize {
        self.nodes[j].count
    }

    /// The scan of node `j`: at every cell, the objective at the best γ and K in the box for
    /// its position (non-finite values as +∞) and that point, from the sums in O(1) a cell:
    /// [`Problem::projected_objective`]'s arithmetic on these sums. `problem` is the node's,
    /// with this box and all the measurements absorbed; in the fixed-lag mode the sums hold the
    /// dropped measurements too, so the scan is of every measurement, and `problem`'s folded
    /// model is not added (the caller's problem has none).
    pub fn cells(&self, j: usize, problem: &Problem) -> Vec<(f64, Vector5<f64>)> {
        debug_assert_eq!(*problem.bounds, self.bounds);
        debug_assert!(problem.folded.is_none());
        let node = &self.nodes[j];
        debug_assert_eq!(
            node.count,
            self.dropped + problem.positions.len().min(problem.rss.len())
        );
        (0..SCAN_CELLS)
            .map(|c| {
                let [l, ll, r, lr, rr] = &node.sums;
                let sums = kernel::Sums {
                    theta: cell_point(&self.bounds, c),
                    n: node.count as f64,
                    l: l.get(c),
                    ll: ll.get(c),
                    r: r.get(c),
                    lr: lr.get(c),
                    rr: rr.get(c),
                    qu: [0.0; 3],
                    lqu: [0.0; 3],
                    qur: [0.0; 3],
                    qquu: [0.0; 6],
                };
                let (t, f) = problem.projected_from(&sums);
                (if f.is_finite() { f } else { f64::INFINITY }, t)
            })
            .collect()
    }
}
