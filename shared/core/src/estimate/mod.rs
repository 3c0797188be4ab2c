//! Maximum-likelihood (or MAP) estimation of every node's parameters (docs/architecture.md).
//!
//! With Gaussian noise the likelihood of node j's measurements is maximised by the weighted
//! nonlinear least-squares fit  min_θ ½ Σ_i (y_ij − μ_j(x_i; θ))² / σ_j², θ in the scenario's box;
//! the MAP objective adds the prior's ½ Σ_a w_a (θ_a − c_a)² ([`Prior`]). The information matrix
//! is block diagonal, so the M nodes are M independent 5-parameter fits.
//!
//! The solver ([`lm`]) is a box-constrained Levenberg–Marquardt with the analytic Jacobian:
//! Marquardt's scaling, Nielsen's damping rule, a projected step, the usual active set (a
//! parameter on its bound whose gradient points outward is held there for the step), γ and K
//! projected out at every point ([`Problem::project`]: μ is linear in them), and a convergence
//! test of the bounded problem; a descent that reaches [`MAX_ITERATIONS`] first is flagged. It is
//! written out here rather than taken from the `levenberg-marquardt` crate because that crate
//! has no bounds. The sums over measurements are in [`kernel`].
//!
//! Each fit starts from the last estimate (warm start) and, to escape the mirror ambiguities of
//! distance-only data, from the best basins of a scan of the whole box: the objective with γ and
//! K projected out is a function of the position alone, evaluated on a grid ([`scan_starts`]);
//! its local minima, best first, are the other starts. At a grid point that function needs only
//! the count and five running sums over the measurements, kept per node and point ([`scan`]), so
//! the scan costs the same at the ten-thousandth measurement as at the tenth. The lowest
//! objective wins, the earlier start on a tie; the winner is then polished: descended again from
//! half a grid cell to each side in x and y, since one cell can hold two basins.
//!
//! What a step costs is then the descents, each evaluation a pass over the node's measurements.
//! So that a long mission's step costs what it must: every LM descent after the first is
//! abandoned as soon as its own Gauss–Newton model says that it cannot end below the best point
//! found so far ([`lm`]'s `hopeless`); and since the objective only grows as
//! measurements come, a step whose warm-started descent ends below every other basin that the
//! last full search saw ([`Floor`]) stops there, a full search running again at the latest when
//! the measurements have grown by [`SEARCH_GROWTH`].
//!
//! On missions without end, the fixed-lag mode ([`EstimatorSettings::window`]) bounds a step's
//! cost and the memory: measurements that leave the window are folded into a Gaussian prior at
//! the estimate of the step they leave ([`Folded`], [`Estimator`]).

mod cg;
mod kernel;
mod lm;
mod scan;

pub use kernel::{information, Linearisation, Positions};

use crate::model::{NodeParams, PARAMS};
use cg::conjugate_gradients;
use lm::levenberg_marquardt;
use nalgebra::{Matrix5, Vector3, Vector5};
use serde::{Deserialize, Serialize};

/// Largest number of iterations of one descent; a descent stopped there is flagged
/// ([`Status::Capped`]).
pub const MAX_ITERATIONS: usize = 1000;

/// The box θ is constrained to: [γ, K, s_x, s_y, s_z] each as (low, high).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lower bounds.
    pub lo: [f64; PARAMS],
    /// Upper bounds.
    pub hi: [f64; PARAMS],
}

impl Bounds {
    /// Build from (low, high) pairs.
    pub fn from_ranges(r: &[(f64, f64); PARAMS]) -> Self {
        Self {
            lo: r.map(|x| x.0),
            hi: r.map(|x| x.1),
        }
    }

    /// The box centre.
    pub fn centre(&self) -> Vector5<f64> {
        Vector5::from_fn(|i, _| 0.5 * (self.lo[i] + self.hi[i]))
    }

    /// The nearest point of the box.
    pub fn clamp(&self, theta: &Vector5<f64>) -> Vector5<f64> {
        Vector5::from_fn(|i, _| theta[i].clamp(self.lo[i], self.hi[i]))
    }

    /// hi − lo of every parameter.
    pub fn widths(&self) -> [f64; PARAMS] {
        std::array::from_fn(|i| self.hi[i] - self.lo[i])
    }

    /// The ranges as (low, high) pairs.
    pub fn ranges(&self) -> [(f64, f64); PARAMS] {
        std::array::from_fn(|i| (self.lo[i], self.hi[i]))
    }
}

/// Which solver fits each node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    /// Box-constrained Levenberg–Marquardt with the analytic Jacobian.
    #[default]
    Lm,
    /// Nonlinear conjugate gradients (Polak–Ribière, Moré–Thuente line search; the `argmin`
    /// crate), the paper's method, on the box-transformed parameters.
    Cg,
}

impl Solver {
    /// Name as written in configs.
    pub fn name(self) -> &'static str {
        match self {
            Solver::Lm => "lm",
            Solver::Cg => "cg",
        }
    }
}

/// What each node's fit minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// The paper's maximum-likelihood fit: ½ Σ r²/σ².
    #[default]
    Mle,
    /// Maximum a posteriori under the Gaussian prior the planner's information starts from
    /// ([`Prior`]): ½ Σ r²/σ² + ½ Σ_a w_a (θ_a − c_a)².
    Map,
}

impl Objective {
    /// Name as written in configs.
    pub fn name(self) -> &'static str {
        match self {
            Objective::Mle => "mle",
            Objective::Map => "map",
        }
    }
}

/// The Gaussian prior of the MAP objective: precision w_a = 12/(b − a)² (the diagonal of
/// [`crate::fisher::uniform_prior`]) around the box centre c. In the least-squares fit it is
/// five more residuals √w_a (θ_a − c_a): JᵀJ gains diag(w), Jᵀr gains w ⊙ (θ − c).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior {
    /// w_a, 0 for a parameter with an empty range.
    pub precision: [f64; PARAMS],
    /// c_a.
    pub mean: [f64; PARAMS],
}

impl Prior {
    /// The prior of the box.
    pub fn of_box(bounds: &Bounds) -> Self {
        let p = crate::fisher::uniform_prior(&bounds.ranges());
        let c = bounds.centre();
        Self {
            precision: std::array::from_fn(|a| p[(a, a)]),
            mean: std::array::from_fn(|a| c[a]),
        }
    }

    /// ½ Σ w (θ − c)².
    pub fn penalty(&self, theta: &Vector5<f64>) -> f64 {
        (0..PARAMS)
            .map(|a| 0.5 * self.precision[a] * (theta[a] - self.mean[a]).powi(2))
            .sum()
    }

    /// Add the prior's residuals to a linearisation at θ.
    fn augment(&self, lin: &mut Linearisation, theta: &Vector5<f64>) {
        lin.objective += self.penalty(theta);
        for a in 0..PARAMS {
            lin.gradient[a] += self.precision[a] * (theta[a] - self.mean[a]);
            lin.gauss_newton[(a, a)] += self.precision[a];
        }
    }
}

/// What the fixed-lag mode ([`EstimatorSettings::window`]) keeps of one node's measurements
/// that left the window: the quadratic model of their objective at the estimates where they
/// were folded, f(θ) ≈ c + bᵀ(θ − θ₀) + ½ (θ − θ₀)ᵀ H (θ − θ₀), with H their Gauss–Newton
/// matrix (their information at the estimate). It is a Gaussian prior on θ, fixed once folded:
/// a later fold adds its own model, re-centred at this one's θ₀.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Folded {
    /// θ₀: where the first fold linearised.
    pub at: Vector5<f64>,
    /// c: the folded measurements' objective at θ₀ (½ Σ r²/σ²).
    pub value: f64,
    /// b: its gradient at θ₀.
    pub gradient: Vector5<f64>,
    /// H: its Gauss–Newton matrix, Σ g gᵀ/σ², each measurement's at the estimate it was
    /// folded at.
    pub hessian: Matrix5<f64>,
    /// How many measurements it holds.
    pub measurements: usize,
}

impl Folded {
    /// The model of `measurements` measurements whose linearisation at θ₀ is `lin`.
    pub fn new(at: Vector5<f64>, lin: &Linearisation, measurements: usize) -> Self {
        Self {
            at,
            value: lin.objective,
            gradient: lin.gradient,
            hessian: lin.gauss_newton,
            measurements,
        }
    }

    /// Add the model `other` (of other measurements), re-centred at this one's θ₀: with
    /// e = θ₀' − θ₀, other(θ) = c' − b'ᵀe + ½ eᵀH'e + (b' − H'e)ᵀ(θ − θ₀) + ½ (θ − θ₀)ᵀH'(θ − θ₀).
    pub fn add(&mut self, other: &Folded) {
        let e = other.at - self.at;
        let he = other.hessian * e;
        self.value += other.value - other.gradient.dot(&e) + 0.5 * e.dot(&he);
        self.gradient += other.gradient - he;
        self.hessian += other.hessian;
        self.measurements += other.measurements;
    }

    /// The model's value at θ.
    pub fn value_at(&self, theta: &Vector5<f64>) -> f64 {
        let d = theta - self.at;
        self.value + self.gradient.dot(&d) + 0.5 * d.dot(&(self.hessian * d))
    }

    /// The model's gradient at θ.
    pub fn gradient_at(&self, theta: &Vector5<f64>) -> Vector5<f64> {
        self.gradient + self.hessian * (theta - self.at)
    }

    /// Add the model to a linearisation at θ.
    fn augment(&self, lin: &mut Linearisation, theta: &Vector5<f64>) {
        lin.objective += self.value_at(theta);
        lin.gradient += self.gradient_at(theta);
        lin.gauss_newton += self.hessian;
    }
}

/// One node's fit problem: its measurements, the box and, for MAP, the prior; in the fixed-lag
/// mode the measurements in the window and the model of those folded out of it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Problem<'a> {
    pub positions: &'a Positions,
    pub rss: &'a [f64],
    pub noise_var: f64,
    pub bounds: &'a Bounds,
    pub prior: Option<&'a Prior>,
    pub folded: Option<&'a Folded>,
}

impl Problem<'_> {
    /// Objective, gradient and Gauss–Newton matrix at θ.
    pub fn linearise(&self, theta: &Vector5<f64>) -> Linearisation {
        let mut lin = kernel::linearise(self.positions, self.rss, self.noise_var, theta);
        if let Some(p) = self.prior {
            p.augment(&mut lin, theta);
        }
        if let Some(f) = self.folded {
            f.augment(&mut lin, theta);
        }
        lin
    }

    /// The point (γ̂(s), K̂(s), s) with the best γ and K in the box for the position s of θ,
    /// and the linearisation there: the variable projection of the linear parameters, exact
    /// because μ is linear in (γ, K) (from the sums at θ, [`kernel::Sums`]).
    pub fn project(&self, theta: &Vector5<f64>) -> (Vector5<f64>, Linearisation) {
        self.project_with(kernel::sums(self.positions, Some(self.rss), theta))
    }

    fn project_with(&self, sums: kernel::Sums) -> (Vector5<f64>, Linearisation) {
        let theta = &sums.theta;
        let (gamma, k) = self.best_linear(&sums);
        let mut lin = sums.linearisation(gamma, k, self.noise_var);
        let t = Vector5::new(gamma, k, theta[2], theta[3], theta[4]);
        if let Some(p) = self.prior {
            p.augment(&mut lin, &t);
        }
        if let Some(f) = self.folded {
            f.augment(&mut lin, &t);
        }
        (t, lin)
    }

    /// The objective at the best γ and K in the box for the position s of θ, and that point:
    /// [`Problem::project`]'s objective and point, from the cheaper [`kernel::linear_sums`]
    /// (the tests' yardstick of the scan's running sums).
    #[cfg(test)]
    pub fn projected_objective(&self, theta: &Vector5<f64>) -> (Vector5<f64>, f64) {
        self.projected_from(&kernel::linear_sums(self.positions, self.rss, theta))
    }

    /// [`Problem::projected_objective`] at the sums' position from sums taken elsewhere (the
    /// start scan's running sums, [`scan::ScanSums`]): only the count and the sums of
    /// [`kernel::linear_sums`] are read. The weight 1/σ², the box's clamp of (γ, K) and the
    /// prior enter here, not in the sums.
    pub(crate) fn projected_from(&self, sums: &kernel::Sums) -> (Vector5<f64>, f64) {
        let theta = &sums.theta;
        let (gamma, k) = self.best_linear(sums);
        let objective = sums.objective(gamma, k, self.noise_var);
        let t = Vector5::new(gamma, k, theta[2], theta[3], theta[4]);
        (t, objective + self.penalty(&t))
    }

    /// What the objective adds to the measurements' terms at θ: the prior's and the folded
    /// measurements'.
    fn penalty(&self, theta: &Vector5<f64>) -> f64 {
        let p = self.prior.map_or(0.0, |p| p.penalty(theta));
        match self.folded {
            Some(f) => p + f.value_at(theta),
            None => p,
        }
    }

    /// The (γ, K) in the box that minimise the objective at the sums' position: a convex
    /// quadratic in two variables, so the unconstrained minimum if it is in the box, else the
    /// best of the minima along the four edges.
    fn best_linear(&self, sums: &kernel::Sums) -> (f64, f64) {
        let b = self.bounds;
        let (g0, k0) = (sums.theta[0], sums.theta[1]);
        let inv = 1.0 / self.noise_var;
        let (wg, wk, cg, ck) = self.prior.map_or((0.0, 0.0, 0.0, 0.0), |p| {
            (p.precision[0], p.precision[1], p.mean[0], p.mean[1])
        });
        // The objective in (δγ, δK) = (γ − γ₀, K − K₀), up to a constant: ½ δᵀ A δ + cᵀ δ.
        let (mut agg, mut akk, mut agk) = (sums.ll * inv + wg, sums.n * inv + wk, -sums.l * inv);
        let (mut cgv, mut ckv) = (
            sums.lr * inv + wg * (g0 - cg),
            -sums.r * inv + wk * (k0 - ck),
        );
        // The folded measurements' model, a quadratic in all of θ, is one in (δγ, δK) too.
        if let Some(f) = self.folded {
            let g = f.gradient_at(&sums.theta);
            agg += f.hessian[(0, 0)];
            akk += f.hessian[(1, 1)];
            agk += f.hessian[(0, 1)];
            cgv += g[0];
            ckv += g[1];
        }
        let q = |dg: f64, dk: f64| {
            0.5 * (agg * dg * dg + akk * dk * dk) + agk * dg * dk + cgv * dg + ckv * dk
        };
        let (glo, ghi) = (b.lo[0] - g0, b.hi[0] - g0);
        let (klo, khi) = (b.lo[1] - k0, b.hi[1] - k0);
        let det = agg * akk - agk * agk;
        if det > 0.0 {
            let dg = (-cgv * akk + ckv * agk) / det;
            let dk = (-ckv * agg + cgv * agk) / det;
            if (glo..=ghi).contains(&dg) && (klo..=khi).contains(&dk) {
                return (g0 + dg, k0 + dk);
            }
        }
        // Along an edge the other variable's best value, clamped. Not f64::clamp, which panics
        // on a NaN bound: a θ that is not finite (a step from sums that overflowed) gives NaN
        // bounds here, and its NaN objective is then refused by the descent.
        let clamp = |v: f64, lo: f64, hi: f64| {
            if v < lo {
                lo
            } else if v > hi {
                hi
            } else {
                v
            }
        };
        let k_at = |dg: f64| {
            if akk > 0.0 {
                clamp(-(ckv + agk * dg) / akk, klo, khi)
            } else {
                clamp(0.0, klo, khi)
            }
        };
        let g_at = |dk: f64| {
            if agg > 0.0 {
                clamp(-(cgv + agk * dk) / agg, glo, ghi)
            } else {
                clamp(0.0, glo, ghi)
            }
        };
        let candidates = [
            (glo, k_at(glo)),
            (ghi, k_at(ghi)),
            (g_at(klo), klo),
            (g_at(khi), khi),
        ];
        let mut best = candidates[0];
        for &c in &candidates[1..] {
            if q(c.0, c.1) < q(best.0, best.1) {
                best = c;
            }
        }
        (g0 + best.0, k0 + best.1)
    }

    /// The objective at θ (the same number as [`Problem::linearise`]'s).
    pub fn objective(&self, theta: &Vector5<f64>) -> f64 {
        kernel::objective(self.positions, self.rss, self.noise_var, theta) + self.penalty(theta)
    }
}

/// How a descent ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// The convergence test passed: the projected Gauss–Newton step would gain a negligible
    /// fraction of the objective and move the parameters by a negligible fraction of the box.
    Converged,
    /// No step lowered the objective before the test passed.
    Stalled,
    /// [`MAX_ITERATIONS`] iterations ran out before the test passed.
    Capped,
    /// Stopped because it could not end below a point that an earlier descent of the same fit
    /// had reached (see [`fit_node`]); never the status of a fit.
    Abandoned,
}

/// How one descent from one start ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Descent {
    pub theta: Vector5<f64>,
    pub objective: f64,
    pub evaluations: usize,
    pub status: Status,
    /// Why it was abandoned ([`Status::Abandoned`]).
    pub abandoned: Option<lm::Abandon>,
}

/// Estimator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorSettings {
    /// The solver.
    pub solver: Solver,
    /// Number of starts per node (the warm start counts as one).
    pub starts: usize,
    /// Parameter box.
    pub bounds: Bounds,
    /// What the fit minimises.
    pub objective: Objective,
    /// The fixed-lag mode: keep at most this many measurements per node; `None`: every one
    /// (the batch fit). See [`Estimator`].
    pub window: Option<usize>,
}

/// Result of one node's fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeFit {
    /// The estimate.
    pub params: NodeParams,
    /// The objective at the estimate: ½ Σ r², r = (y − μ)/σ, plus the prior's term for MAP.
    pub objective: f64,
    /// Residual evaluations spent over all starts.
    pub evaluations: usize,
    /// Index of the winning start (0 = warm start; `starts + k`: the k-th polishing descent).
    pub start: usize,
    /// How the winning start's descent ended.
    pub status: Status,
    /// The floor of the fit's full search ([`Floor`]); `None` where the fit stopped at the warm
    /// start's descent.
    pub floor: Option<f64>,
}

/// Increments of the 5-D Kronecker sequence (Roberts' R₅): α_i = φ⁻ⁱ, φ the positive root of
/// x⁶ = x + 1. Its points frac(½ + n α) fill the unit cube evenly for every n.
const KRONECKER: [f64; PARAMS] = [
    0.881_271_461_633_569_6,
    0.776_639_389_089_768_3,
    0.684_430_129_585_342_7,
    0.603_168_740_685_728_3,
    0.531_555_397_715_791_4,
];

/// Which increment each parameter [γ, K, s_x, s_y, s_z] takes: the pair whose 2-D projection
/// spreads best (the largest smallest distance among the first 8, 16 and 64 points) goes to
/// the horizontal position, where distance-only data has its mirror images.
const KRONECKER_AXIS: [usize; PARAMS] = [1, 3, 0, 2, 4];

/// Cells of the start scan along each horizontal axis.
pub const SCAN_CELLS_XY: usize = 32;

/// Cells of the start scan along the vertical axis: the box's bottom and top faces, where a
/// column's two basins (the sensor height range is short beside the distances) have their
/// minima.
pub const SCAN_CELLS_Z: usize = 2;

/// Cells of the start scan.
pub const SCAN_CELLS: usize = SCAN_CELLS_XY * SCAN_CELLS_XY * SCAN_CELLS_Z;

/// The scan of the box for one node: at every point of a [`SCAN_CELLS_XY`]² × [`SCAN_CELLS_Z`]
/// grid over the position that includes the box's faces ([`scan::cell_point`]), the objective
/// with the best γ and K for it ([`Problem::projected_objective`]; non-finite as +∞) and that
/// point, each evaluated directly from the measurements: O(points × measurements). The estimator
/// takes the same values from running sums instead ([`scan::ScanSums::cells`]); this is their
/// yardstick in the tests.
#[cfg(test)]
fn scan_direct(problem: &Problem) -> Vec<(f64, Vector5<f64>)> {
    (0..SCAN_CELLS)
        .map(|c| {
            let (t, f) = problem.projected_objective(&scan::cell_point(problem.bounds, c));
            (if f.is_finite() { f } else { f64::INFINITY }, t)
        })
        .collect()
}

/// Up to `count` starts from a scan of the box (`cells`: [`scan::ScanSums::cells`], the
/// objective with the best γ and K at every grid point, and that point): the points no
/// neighbour beats (the local minima of the grid, ties to the earlier point), best first. A grid
/// with fewer local minima gives fewer starts.
fn scan_starts(cells: &[(f64, Vector5<f64>)], count: usize) -> Vec<Vector5<f64>> {
    let values: Vec<f64> = cells.iter().map(|c| c.0).collect();
    scan_minima(&values, count)
        .into_iter()
        .map(|c| cells[c].1)
        .collect()
}

/// The cells of the scan's values `cells` that no neighbour beats, best first, at most `count`
/// (see [`scan_starts`]).
fn scan_minima(cells: &[f64], count: usize) -> Vec<usize> {
    if count == 0 {
        return Vec::new();
    }
    let dims = [SCAN_CELLS_XY, SCAN_CELLS_XY, SCAN_CELLS_Z];
    // (objective, cell) orders the cells, ties to the earlier one.
    let order = |a: &usize, b: &usize| cells[*a].total_cmp(&cells[*b]).then(a.cmp(b));
    let is_minimum = |c: usize| {
        let ix = scan::coords(c).map(|i| i as isize);
        (0..9).all(|k| {
            let d = [k % 3, k / 3 % 3, 1].map(|v| v as isize - 1);
            let nb: [isize; 3] = std::array::from_fn(|a| ix[a] + d[a]);
            let inside = (0..3).all(|a| (0..dims[a] as isize).contains(&nb[a]));
            if !inside || d == [0, 0, 0] {
                return true;
            }
            let other = nb[0] as usize + dims[0] * (nb[1] as usize + dims[1] * nb[2] as usize);
            order(&c, &other).is_lt()
        })
    };
    let mut minima: Vec<usize> = (0..cells.len().min(SCAN_CELLS))
        .filter(|&c| cells[c].is_finite() && is_minimum(c))
        .collect();
    minima.sort_by(order);
    minima.truncate(count);
    minima
}

/// Start `index` of a fit that the scan did not fill: 0 is the warm start; the others are the
/// points of a 5-D Kronecker sequence over the whole box. The solver replaces a start's γ and K
/// at once by the best ones for its position ([`Problem::project`]), so what the sequence
/// spreads is the position.
pub fn start_point(bounds: &Bounds, warm: &Vector5<f64>, index: usize) -> Vector5<f64> {
    if index == 0 {
        return *warm;
    }
    Vector5::from_fn(|a, _| {
        let v = 0.5 + KRONECKER[KRONECKER_AXIS[a]] * index as f64;
        bounds.lo[a] + (v - v.floor()) * (bounds.hi[a] - bounds.lo[a])
    })
}

/// Fit one node from its measurements (`positions[i]`, `rss[i]`), starting at `warm`. The start
/// scan's sums are taken here from all the measurements; [`Estimator`] keeps them from step to
/// step instead.
pub fn fit_node(
    positions: &Positions,
    rss: &[f64],
    noise_var: f64,
    warm: &NodeParams,
    settings: &EstimatorSettings,
) -> NodeFit {
    let scan = (settings.starts > 1).then(|| {
        let mut s = scan::ScanSums::new(&settings.bounds, 1);
        s.absorb(positions, &[rss]);
        s
    });
    let data = NodeData {
        positions,
        rss,
        noise_var,
        folded: None,
    };
    fit_node_scanned(data, warm, settings, scan.as_ref().map(|s| (s, 0)), None)
}

/// One node's data as a fit sees it: the measurements (in the fixed-lag mode, those in the
/// window), their noise variance, and the model of those folded out of the window.
#[derive(Debug, Clone, Copy)]
struct NodeData<'a> {
    positions: &'a Positions,
    rss: &'a [f64],
    noise_var: f64,
    folded: Option<&'a Folded>,
}

/// What a fit's full search showed of the basins other than its winner's: none of them ends
/// below `floor` (the lowest end point, or bound on one, of the descents that went elsewhere;
/// +∞ where all went to the winner). The objective only grows as measurements come (every term
/// is a square; the prior stays), so while a later warm-started fit ends below the floor of the
/// last full search, no basin that search saw can have overtaken it ([`Estimator::update`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Floor {
    /// The number of measurements at the full search.
    measurements: usize,
    /// The lowest that any other basin seen could end.
    floor: f64,
}

/// [`fit_node`] with the start scan's sums of the node (`scan`: the sums and the node's index
/// in them), which hold exactly these measurements; `None` only for a single start.
/// `light`: the floor of the node's last full search, if the fit may stop at the warm start's
/// descent: it does where that descent ends below the floor and within half a scan cell of
/// `warm` ([`Floor`]); otherwise it searches from every start and polishes.
fn fit_node_scanned(
    data: NodeData,
    warm: &NodeParams,
    settings: &EstimatorSettings,
    scan: Option<(&scan::ScanSums, usize)>,
    light: Option<f64>,
) -> NodeFit {
    let b = &settings.bounds;
    let prior = (settings.objective == Objective::Map).then(|| Prior::of_box(b));
    let problem = Problem {
        positions: data.positions,
        rss: data.rss,
        noise_var: data.noise_var,
        bounds: b,
        prior: prior.as_ref(),
        folded: data.folded,
    };
    let warm_v = b.clamp(&warm.to_vector());
    let starts = settings.starts.max(1);
    // Every descent, with its start number.
    let mut descents: Vec<(usize, Descent)> = Vec::new();
    // The lowest end point so far: (start, descent).
    let mut best: Option<(usize, Descent)> = None;
    // One descent from `theta0`, start number `start`: it replaces `best` if it ends lower. The
    // LM descents after the first are abandoned where they cannot end below `best`.
    let mut descend = |theta0: &Vector5<f64>, start: usize, best: &mut Option<(usize, Descent)>| {
        let d = match settings.solver {
            Solver::Lm => levenberg_marquardt(&problem, theta0, best.map(|(_, f)| f.objective)),
            Solver::Cg => conjugate_gradients(&problem, theta0),
        };
        let candidate = d.status != Status::Abandoned && d.objective.is_finite();
        if candidate && best.is_none_or(|(_, f)| d.objective < f.objective) {
            *best = Some((start, d));
        }
        descents.push((start, d));
    };
    descend(&warm_v, 0, &mut best);
    let half_cell = |axis: usize| 0.5 * (b.hi[axis] - b.lo[axis]) / (SCAN_CELLS_XY - 1) as f64;
    let near_warm = |t: &Vector5<f64>| (2..4).all(|a| (t[a] - warm_v[a]).abs() <= half_cell(a));
    let stop = match (light, best) {
        (Some(floor), Some((_, w))) => starts > 1 && w.objective < floor && near_warm(&w.theta),
        _ => false,
    };
    let mut searched = false;
    if !stop && starts > 1 {
        searched = true;
        // The scan's sums hold every measurement, the folded ones too: its starts are the
        // basins of the batch objective, from which the descents minimise this one.
        let batch = Problem {
            folded: None,
            ..problem
        };
        let scanned = match scan {
            Some((sums, j)) => scan_starts(&sums.cells(j, &batch), starts - 1),
            None => Vec::new(),
        };
        for s in 1..starts {
            let theta0 = match scanned.get(s - 1) {
                Some(t) => *t,
                None => start_point(b, &warm_v, s),
            };
            descend(&theta0, s, &mut best);
        }
        // Polish: a scan cell can hold two basins, so the winner is descended again from half
        // a cell to each side in x and y; a better end point replaces it.
        if let Some((_, winner)) = best {
            for (k, (axis, sign)) in [(2, -1.0), (2, 1.0), (3, -1.0), (3, 1.0)]
                .into_iter()
                .enumerate()
            {
                let mut theta0 = winner.theta;
                theta0[axis] += sign * half_cell(axis);
                descend(&b.clamp(&theta0), starts + k, &mut best);
            }
        }
    }
    // The scan counts one evaluation a point, as when it evaluated each from the measurements.
    let evaluations = descents.iter().map(|(_, d)| d.evaluations).sum::<usize>()
        + if searched { SCAN_CELLS } else { 0 };
    let floor = searched.then(|| match best {
        Some((w, winner)) => descents
            .iter()
            .filter(|(s, d)| *s != w && !lm::same_point(&problem, &d.theta, &winner.theta))
            .map(|(_, d)| match (d.status, d.abandoned) {
                (Status::Converged, _) => d.objective,
                (_, Some(lm::Abandon(v))) => v,
                _ => f64::NEG_INFINITY,
            })
            .fold(f64::INFINITY, f64::min),
        None => f64::NEG_INFINITY,
    });
    match best {
        Some((start, d)) => NodeFit {
            params: NodeParams::from_vector(&d.theta),
            objective: d.objective,
            evaluations,
            start,
            status: d.status,
            floor,
        },
        None => NodeFit {
            params: NodeParams::from_vector(&warm_v),
            objective: problem.objective(&warm_v),
            evaluations,
            start: 0,
            status: Status::Stalled,
            floor,
        },
    }
}

/// The whole-network estimator: every measurement so far, the start scan's running sums, the
/// current estimate, and the accumulated information at the estimate.
///
/// In the fixed-lag mode ([`EstimatorSettings::window`] = W) it keeps at most 2W measurements:
/// once an update has 2W, every one but the last W is folded into a Gaussian prior per node, the
/// quadratic model of their objective at the estimate just made ([`Folded`]), and dropped. The
/// fits then minimise that model plus the window's terms, and the information of the folded
/// measurements is theirs at the estimates they were folded at. A step's cost and the memory
/// are bounded by the window whatever the mission's length; the price is that a basin the
/// folded measurements' model excludes cannot win again (docs/architecture.md, "Missions
/// without end"). The start scan's sums, which cost nothing to keep, go on holding every
/// measurement.
#[derive(Debug, Clone)]
pub struct Estimator {
    settings: EstimatorSettings,
    noise_var: Vec<f64>,
    prior: Option<crate::fisher::Block>,
    /// The measurements kept: every one, or the window's.
    positions: Positions,
    /// rss[j][i]: node j in measurement i.
    rss: Vec<Vec<f64>>,
    /// Each node's folded measurements (fixed-lag mode).
    folded: Vec<Option<Folded>>,
    /// How many measurements have been folded and dropped.
    dropped: usize,
    /// The start scan's sums of every node, brought up to date at each update (with more than
    /// one start).
    scan: Option<scan::ScanSums>,
    estimate: Vec<NodeParams>,
    /// Each node's last full search ([`SEARCH_GROWTH`]).
    searched: Vec<Option<Floor>>,
    evaluations: usize,
    capped: usize,
}

/// A node's fit searches from every start and polishes ([`fit_node`]) at least once its
/// measurements have grown by this fraction since its last full search (so at every update
/// while they number under 1 / this). In between, a fit stops at the warm start's descent where
/// that ends below the last search's [`Floor`] and within half a scan cell of the last
/// estimate: a basin not seen by the last search is looked for again no later than this.
pub const SEARCH_GROWTH: f64 = 0.01;

impl Estimator {
    /// A fresh estimator for nodes with these noise variances; the estimate starts at the box
    /// centre. `prior`: start the information at the uniform prior of the box.
    pub fn new(settings: EstimatorSettings, noise_var: Vec<f64>, prior: bool) -> Self {
        let m = noise_var.len();
        let centre = NodeParams::from_vector(&settings.bounds.centre());
        Self {
            prior: prior.then(|| crate::fisher::uniform_prior(&settings.bounds.ranges())),
            settings,
            noise_var,
            positions: Positions::new(),
            rss: vec![Vec::new(); m],
            folded: vec![None; m],
            dropped: 0,
            scan: (settings.starts > 1).then(|| scan::ScanSums::new(&settings.bounds, m)),
            estimate: vec![centre; m],
            searched: vec![None; m],
            evaluations: 0,
            capped: 0,
        }
    }

    /// Record one measurement of every node from `position`.
    pub fn add(&mut self, position: Vector3<f64>, rss: &[f64]) {
        self.positions.push(&position);
        for (r, y) in self.rss.iter_mut().zip(rss) {
            r.push(*y);
        }
    }

    /// Number of measurements recorded (the folded ones included).
    pub fn measurements(&self) -> usize {
        self.dropped + self.positions.len()
    }

    /// Number of measurements kept (in the fixed-lag mode, the window's).
    pub fn kept(&self) -> usize {
        self.positions.len()
    }

    /// Each node's folded measurements, if any have been folded (fixed-lag mode).
    pub fn folded(&self) -> &[Option<Folded>] {
        &self.folded
    }

    /// Re-estimate every node from all measurements, warm-started at the last estimate. The
    /// start scan adds only the measurements since the last update to its sums; the full
    /// search runs as [`SEARCH_GROWTH`] says. In the fixed-lag mode the update ends by folding
    /// the measurements beyond the window, if 2W are kept.
    pub fn update(&mut self) {
        use rayon::prelude::*;
        if let Some(scan) = &mut self.scan {
            scan.absorb(&self.positions, &self.rss);
        }
        let scan = self.scan.as_ref();
        let n = self.measurements();
        let fits: Vec<NodeFit> = (0..self.estimate.len())
            .into_par_iter()
            .map(|j| {
                let light = self.searched[j]
                    .filter(|f| (n as f64) < f.measurements as f64 * (1.0 + SEARCH_GROWTH))
                    .map(|f| f.floor);
                let data = NodeData {
                    positions: &self.positions,
                    rss: &self.rss[j],
                    noise_var: self.noise_var[j],
                    folded: self.folded[j].as_ref(),
                };
                fit_node_scanned(
                    data,
                    &self.estimate[j],
                    &self.settings,
                    scan.map(|s| (s, j)),
                    light,
                )
            })
            .collect();
        for ((e, searched), f) in self.estimate.iter_mut().zip(&mut self.searched).zip(&fits) {
            *e = f.params;
            if let Some(floor) = f.floor {
                *searched = Some(Floor {
                    measurements: n,
                    floor,
                });
            }
        }
        self.evaluations = fits.iter().map(|f| f.evaluations).sum();
        self.capped = fits.iter().filter(|f| f.status == Status::Capped).count();
        self.fold_if_due();
    }

    /// Fixed-lag mode: with 2W measurements kept, fold all but the last W into each node's
    /// [`Folded`] at its current estimate and drop them. The objective changes (their exact
    /// terms become the model), so the floors of earlier searches no longer hold and the next
    /// update searches in full. The start scan's sums keep them.
    fn fold_if_due(&mut self) {
        let Some(window) = self.settings.window else {
            return;
        };
        let kept = self.positions.len();
        if kept < window.saturating_mul(2) {
            return;
        }
        let k = kept - window;
        let old = self.positions.split_front(k);
        for j in 0..self.estimate.len() {
            let take = k.min(self.rss[j].len());
            let rss: Vec<f64> = self.rss[j].drain(..take).collect();
            let at = self.estimate[j].to_vector();
            let lin = kernel::linearise(&old, &rss, self.noise_var[j], &at);
            let model = Folded::new(at, &lin, rss.len());
            match &mut self.folded[j] {
                Some(f) => f.add(&model),
                None => self.folded[j] = Some(model),
            }
            self.searched[j] = None;
        }
        self.dropped += k;
        if let Some(scan) = &mut self.scan {
            scan.dropped(k);
        }
    }

    /// Residual evaluations of the last update.
    pub fn evaluations(&self) -> usize {
        self.evaluations
    }

    /// Nodes whose fit in the last update came from a descent stopped at the iteration cap.
    pub fn capped(&self) -> usize {
        self.capped
    }

    /// The current estimate.
    pub fn estimate(&self) -> &[NodeParams] {
        &self.estimate
    }

    /// Known noise variances.
    pub fn noise_var(&self) -> &[f64] {
        &self.noise_var
    }

    /// Accumulated information (prior plus every measurement) evaluated at `params`; in the
    /// fixed-lag mode the folded measurements' information is theirs at the estimates where
    /// they were folded.
    pub fn information_at(&self, params: &[NodeParams]) -> Vec<crate::fisher::Block> {
        let mut blocks = crate::fisher::accumulated_information(
            self.prior,
            &self.positions,
            params,
            &self.noise_var,
        );
        for (b, f) in blocks.iter_mut().zip(&self.folded) {
            if let Some(f) = f {
                *b += f.hessian;
            }
        }
        blocks
    }

    /// Accumulated information at the current estimate.
    pub fn information(&self) -> Vec<crate::fisher::Block> {
        self.information_at(&self.estimate)
    }
}

#[cfg(test)]
mod reference;
#[cfg(test)]
mod survey;
#[cfg(test)]
mod tests;
