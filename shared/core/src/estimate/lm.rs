//! The box-constrained Levenberg–Marquardt solver (Marquardt scaling, Nielsen damping, γ and K
//! projected out) and the convergence test of the bounded problem.

use super::{Descent, Linearisation, Problem, Status, MAX_ITERATIONS};
use crate::model::PARAMS;
use nalgebra::{Matrix5, Vector5};

/// The convergence test's bound on the projected Gauss–Newton decrement, relative to 1 + the
/// objective: what a full step could still gain.
const DECREMENT_TOLERANCE: f64 = 1e-12;

/// The convergence test's bound on that step, relative to the box's width in every parameter.
const STEP_TOLERANCE: f64 = 1e-6;

/// Damping beyond which no step is tried.
const MAX_DAMPING: f64 = 1e16;

/// The parameters a step may move: those with a range, less those on a bound whose gradient
/// points out of the box (the active set).
fn free_set(problem: &Problem, theta: &Vector5<f64>, grad: &Vector5<f64>) -> [bool; 5] {
    let b = problem.bounds;
    std::array::from_fn(|a| {
        let at_lo = theta[a] <= b.lo[a] && grad[a] > 0.0;
        let at_hi = theta[a] >= b.hi[a] && grad[a] < 0.0;
        !(at_lo || at_hi) && b.hi[a] > b.lo[a]
    })
}

/// The system (H + μ D) δ = −g restricted to the free parameters (the others get δ = 0), with
/// Marquardt's scaling D = diag(H); μ = 0 is the Gauss–Newton step.
fn restricted(lin: &Linearisation, free: &[bool; 5], damping: f64) -> (Matrix5<f64>, Vector5<f64>) {
    let h = &lin.gauss_newton;
    let mut a = *h;
    let mut b = -lin.gradient;
    for i in 0..PARAMS {
        if free[i] {
            a[(i, i)] += damping * h[(i, i)].max(1e-12);
        } else {
            for j in 0..PARAMS {
                a[(i, j)] = 0.0;
                a[(j, i)] = 0.0;
            }
            a[(i, i)] = 1.0;
            b[i] = 0.0;
        }
    }
    (a, b)
}

/// A damped step and the system it solves.
struct DampedStep {
    /// The damped, restricted matrix A.
    a: Matrix5<f64>,
    /// The restricted right-hand side b = −g on the free parameters.
    b: Vector5<f64>,
    /// δ = A⁻¹ b.
    step: Vector5<f64>,
    /// The parameters the step moves.
    free: [bool; 5],
}

/// The damped step from θ on the free parameters: a parameter on a bound that the step would
/// push out of the box is held there and the step solved again, so that the clamp into the box
/// never cuts a step computed as if that parameter moved. `None` where A is not positive
/// definite.
fn damped_step(
    problem: &Problem,
    theta: &Vector5<f64>,
    lin: &Linearisation,
    mut free: [bool; 5],
    damping: f64,
) -> Option<DampedStep> {
    let bounds = problem.bounds;
    loop {
        let (a, b) = restricted(lin, &free, damping);
        let step = a.cholesky()?.solve(&b);
        let mut held = false;
        for i in 0..PARAMS {
            let out = (theta[i] <= bounds.lo[i] && step[i] < 0.0)
                || (theta[i] >= bounds.hi[i] && step[i] > 0.0);
            if free[i] && out {
                free[i] = false;
                held = true;
            }
        }
        if !held {
            return Some(DampedStep { a, b, step, free });
        }
    }
}

/// The Gauss–Newton step on the free parameters at θ, δ = −H_FF⁻¹ g_F (g_F the projected
/// gradient), and what it would gain on the model, ½ g_Fᵀ H_FF⁻¹ g_F; `None` where H_FF is
/// not positive definite.
fn gauss_newton(
    problem: &Problem,
    theta: &Vector5<f64>,
    lin: &Linearisation,
) -> Option<(Vector5<f64>, f64)> {
    let free = free_set(problem, theta, &lin.gradient);
    let (a, b) = restricted(lin, &free, 0.0);
    let step = a.cholesky()?.solve(&b);
    Some((step, 0.5 * b.dot(&step)))
}

/// The convergence test of the bounded problem at θ: the Gauss–Newton step on the free
/// parameters ([`gauss_newton`]) would lower the objective by at most
/// [`DECREMENT_TOLERANCE`] · (1 + f), and move no parameter by more than [`STEP_TOLERANCE`] of
/// its range once clamped into the box.
pub(super) fn converged(problem: &Problem, theta: &Vector5<f64>, lin: &Linearisation) -> bool {
    converged_with(problem, theta, lin, gauss_newton(problem, theta, lin))
}

/// [`converged`] with the Gauss–Newton step at θ already taken.
fn converged_with(
    problem: &Problem,
    theta: &Vector5<f64>,
    lin: &Linearisation,
    gn: Option<(Vector5<f64>, f64)>,
) -> bool {
    let Some((step, decrement)) = gn else {
        return false;
    };
    // A NaN decrement fails the test too.
    let small = decrement <= DECREMENT_TOLERANCE * (1.0 + lin.objective);
    if !small {
        return false;
    }
    let bounds = problem.bounds;
    let trial = bounds.clamp(&(theta + step));
    (0..PARAMS).all(|i| {
        let w = bounds.hi[i] - bounds.lo[i];
        (trial[i] - theta[i]).abs() <= STEP_TOLERANCE * w
    })
}

/// How many times the Gauss–Newton model's gain a descent is credited with before it is judged
/// unable to pass the bar ([`hopeless`]): near a minimum the model's gain is the gain; farther
/// out the factor stands for what the model misses.
const REACH: f64 = 100.0;

/// Within this fraction of the box's width in x, y and z of each other, two end points are one
/// ([`same_point`]).
const SAME_POINT: f64 = 1e-3;

/// Why a descent was abandoned ([`hopeless`]): it would end no lower than this, which is above
/// the bar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Abandon(pub f64);

/// Whether the descent at θ cannot end below `bar` (the objective at the lowest end point that
/// the fit has found so far), so that going on would not change the fit: [`REACH`] times the
/// Gauss–Newton model's gain from θ (`gn`: [`gauss_newton`] at θ) leaves the objective above
/// the bar (that value, then). A point whose model has no step (H not positive definite) is
/// never judged. (A second test, that the model's step lands in the bar's own basin, cost a
/// final fit its optimum on the survey, where few measurements leave the objective flat, and
/// was dropped.)
fn hopeless(lin: &Linearisation, gn: Option<(Vector5<f64>, f64)>, bar: f64) -> Option<Abandon> {
    let (_, decrement) = gn?;
    if !(decrement.is_finite() && lin.objective.is_finite()) {
        return None;
    }
    let margin = 1e-9 * (1.0 + bar.abs());
    let reach = lin.objective - REACH * decrement;
    (reach > bar + margin).then_some(Abandon(reach))
}

/// Whether `a` and `b` are at one point of the box: within [`SAME_POINT`] of each other's
/// position.
pub(crate) fn same_point(problem: &Problem, a: &Vector5<f64>, b: &Vector5<f64>) -> bool {
    let w = problem.bounds;
    (2..PARAMS).all(|i| (a[i] - b[i]).abs() <= SAME_POINT * (w.hi[i] - w.lo[i]))
}

/// Box-constrained Levenberg–Marquardt from `theta0`, with the linear parameters projected
/// out: every point it evaluates, the start included, takes the best γ and K in the box for its
/// position ([`Problem::project`]), so the steps need not follow the long γ–K valleys of
/// distance-only data.
///
/// With a `bar` (the lowest end point of the fit's earlier descents), the descent is abandoned
/// ([`Status::Abandoned`]) at the first iterate from which it cannot end below the bar
/// ([`hopeless`]); its end point is then no candidate.
pub(crate) fn levenberg_marquardt(
    problem: &Problem,
    theta0: &Vector5<f64>,
    bar: Option<f64>,
) -> Descent {
    let bounds = problem.bounds;
    let (mut theta, mut lin) = problem.project(&bounds.clamp(theta0));
    let mut evaluations = 1;
    // Nielsen's damping: μ shrinks after a step by how well the Gauss–Newton model predicted
    // the decrease, and grows ever faster after failed steps.
    let mut mu = 1e-3;
    let mut nu = 2.0;
    let end = |theta, lin: &Linearisation, evaluations, status| Descent {
        theta,
        objective: lin.objective,
        evaluations,
        status,
        abandoned: None,
    };
    for _ in 0..MAX_ITERATIONS {
        let gn = gauss_newton(problem, &theta, &lin);
        if converged_with(problem, &theta, &lin, gn) {
            return end(theta, &lin, evaluations, Status::Converged);
        }
        if let Some(why) = bar.and_then(|bar| hopeless(&lin, gn, bar)) {
            return Descent {
                abandoned: Some(why),
                ..end(theta, &lin, evaluations, Status::Abandoned)
            };
        }
        let free = free_set(problem, &theta, &lin.gradient);
        loop {
            if mu > MAX_DAMPING {
                return end(theta, &lin, evaluations, Status::Stalled);
            }
            let Some(DampedStep {
                a,
                b,
                step,
                free: moved,
            }) = damped_step(problem, &theta, &lin, free, mu)
            else {
                mu *= nu;
                nu *= 2.0;
                continue;
            };
            let (trial, t) = problem.project(&bounds.clamp(&(theta + step)));
            evaluations += 1;
            if t.objective.is_finite() && t.objective < lin.objective {
                // The model's decrease −gᵀδ − ½ δᵀHδ = ½ (−gᵀδ + δᵀ μD δ), μD = A − H.
                let damping = a - restricted(&lin, &moved, 0.0).0;
                let predicted = 0.5 * (b.dot(&step) + step.dot(&(damping * step)));
                let rho = (lin.objective - t.objective) / predicted.max(f64::MIN_POSITIVE);
                mu *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                mu = mu.max(1e-12);
                nu = 2.0;
                theta = trial;
                lin = t;
                break;
            }
            mu *= nu;
            nu *= 2.0;
        }
    }
    let status = if converged(problem, &theta, &lin) {
        Status::Converged
    } else {
        Status::Capped
    };
    end(theta, &lin, evaluations, status)
}
