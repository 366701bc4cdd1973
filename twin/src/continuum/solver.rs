//! Finite-volume Newton solver of the scaled problem (see the module docs of `continuum`).
//!
//! Nodes `xi_i = i h / (N - 1)`; node `i` owns the control volume between the midpoints to
//! its neighbours (half cells at the walls). The conducted flux between nodes is
//! `J = mean(sqrt(theta) f3) (theta_{i+1} - theta_i) / dxi`; at a wall it is the wall
//! condition itself, so the discrete energy budget (wall work in = dissipation) holds
//! exactly, and the speed is integrated with the same trapezoid weights.

use crate::TwinError;

use super::{ContinuumModel, Node, Posing, RadialDistribution};

/// Iterates of `w = ln(v / (vmax - v))` are kept within this (1 - v/vmax ~ 4e-18).
pub(crate) const W_CLAMP: f64 = 40.0;
/// A converged state beyond this is reported as unresolvable packing (1 - v/vmax < 1e-13).
const W_DENSE_LIMIT: f64 = 30.0;
/// Scaled residual at which Newton stops, and the one it accepts when round-off stops
/// the line search first (very dilute or very dense beds).
const TOLERANCE: f64 = 1e-10;
const ROUND_OFF_TOLERANCE: f64 = 1e-8;
const MAX_ITERATIONS: u32 = 60;
/// Largest Newton change of any `w_i` (and of `ln S`, `ln H`) in one step.
const MAX_STEP_W: f64 = 2.0;
const MAX_STEP_LN: f64 = 1.0;

/// The solver's unknowns.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub(crate) struct Scaled {
    pub w: Vec<f64>,
    pub ln_s: f64,
    /// `ln(H / sigma)`; fixed except in posing (c).
    pub ln_h: f64,
}

/// The scaled conditions that close the problem.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Target {
    /// (a): `U / sqrt(P / rho)` at a fixed scaled gap.
    Speed { ln_speed: f64, h: f64 },
    /// (b): mean solid fraction at a fixed scaled gap.
    Mean { ln_mean: f64, h: f64 },
    /// (c): scaled speed and solid height `integral v dxi`; `min_h` is the packed bed.
    SpeedInventory {
        ln_speed: f64,
        ln_solid_height: f64,
        min_h: f64,
    },
}

impl Target {
    fn fixed_h(&self) -> Option<f64> {
        match *self {
            Target::Speed { h, .. } | Target::Mean { h, .. } => Some(h),
            Target::SpeedInventory { .. } => None,
        }
    }

    /// Number of unknowns besides the `w_i`: `ln S`, and `ln H` in posing (c).
    fn extra(&self) -> usize {
        if self.fixed_h().is_some() {
            1
        } else {
            2
        }
    }

    /// The same target at another value of its continued parameter.
    fn with_parameter(&self, value: f64) -> Target {
        match *self {
            Target::Speed { h, .. } => Target::Speed { ln_speed: value, h },
            Target::SpeedInventory {
                ln_solid_height,
                min_h,
                ..
            } => Target::SpeedInventory {
                ln_speed: value,
                ln_solid_height,
                min_h,
            },
            Target::Mean { h, .. } => Target::Mean { ln_mean: value, h },
        }
    }

    /// The continued parameter: the scaled speed, or the mean solid fraction in (b).
    fn parameter(&self) -> f64 {
        match *self {
            Target::Speed { ln_speed, .. } | Target::SpeedInventory { ln_speed, .. } => ln_speed,
            Target::Mean { ln_mean, .. } => ln_mean,
        }
    }
}

/// One solve request, in scaled form.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Case {
    pub speed_m_s: f64,
    pub posing: Posing,
    pub target: Target,
}

/// A target and the fraction of the wall energy fluxes switched on: 1 is the real
/// problem; 0 makes the walls adiabatic, and then a uniform bed is an exact solution
/// (the start of the wall homotopy).
#[derive(Debug, Clone, Copy)]
struct Problem {
    target: Target,
    wall_flux: f64,
}

impl Problem {
    fn real(target: Target) -> Problem {
        Problem {
            target,
            wall_flux: 1.0,
        }
    }
}

/// Integrals of a state: scaled speed `U / sqrt(P / rho)` and solid height.
pub(crate) struct Sums {
    pub speed: f64,
    pub solid_height: f64,
}

impl Sums {
    pub fn of(model: &ContinuumModel, x: &Scaled) -> Sums {
        let n = x.w.len();
        let dxi = x.ln_h.exp() / (n - 1) as f64;
        let s = x.ln_s.exp();
        let (mut q, mut v) = (0.0, 0.0);
        for (i, &w) in x.w.iter().enumerate() {
            let nd = model.node(w);
            let wt = weight(i, n);
            q += wt * nd.q.re;
            v += wt * nd.v.re;
            if i == 0 {
                q += nd.sl.re / model.bottom.slip / dxi;
            }
            if i == n - 1 {
                q += nd.sl.re / model.top.slip / dxi;
            }
        }
        Sums {
            speed: s * q * dxi,
            solid_height: v * dxi,
        }
    }
}

fn weight(i: usize, n: usize) -> f64 {
    if i == 0 || i == n - 1 {
        0.5
    } else {
        1.0
    }
}

/// A dense constraint row: residual, derivative in each `w_i`, in `ln S` and in `ln H`.
#[derive(Debug, Clone, Default)]
struct Row {
    r: f64,
    dw: Vec<f64>,
    d: [f64; 2],
}

/// Residuals and Jacobian at one iterate.
#[derive(Debug, Clone, Default)]
struct System {
    /// Node residuals and their scales (the size of the largest term in each balance).
    r: Vec<f64>,
    scale: Vec<f64>,
    /// Tridiagonal block: sub-, main and super-diagonal.
    dl: Vec<f64>,
    d: Vec<f64>,
    du: Vec<f64>,
    /// `d r_i / d ln S` and `d r_i / d ln H`.
    col: [Vec<f64>; 2],
    rows: Vec<Row>,
}

impl System {
    fn assemble(model: &ContinuumModel, problem: &Problem, x: &Scaled) -> System {
        let n = x.w.len();
        let h = x.ln_h.exp();
        let dxi = h / (n - 1) as f64;
        let s = x.ln_s.exp();
        let s2 = s * s;
        let nodes: Vec<Node> = x.w.iter().map(|&w| model.node(w)).collect();
        let (kb, kt) = (model.bottom, model.top);

        // Fluxes between nodes and their derivatives in the left and right w.
        let mut flux = vec![0.0; n - 1];
        let mut dflux_l = vec![0.0; n - 1];
        let mut dflux_r = vec![0.0; n - 1];
        for i in 0..n - 1 {
            let (a, b) = (&nodes[i], &nodes[i + 1]);
            let abar = 0.5 * (a.a.re + b.a.re);
            let dth = b.th.re - a.th.re;
            flux[i] = abar * dth / dxi;
            dflux_l[i] = (0.5 * a.a.du * dth - abar * a.th.du) / dxi;
            dflux_r[i] = (0.5 * b.a.du * dth + abar * b.th.du) / dxi;
        }

        let mut sys = System {
            r: vec![0.0; n],
            scale: vec![0.0; n],
            dl: vec![0.0; n - 1],
            d: vec![0.0; n],
            du: vec![0.0; n - 1],
            col: [vec![0.0; n], vec![0.0; n]],
            rows: Vec::with_capacity(2),
        };
        for (i, nd) in nodes.iter().enumerate() {
            let vol = weight(i, n) * dxi;
            let src = vol * (s2 * nd.q.re - nd.g.re);
            let mut r = src;
            let mut scale = vol * (s2 * nd.q.re + nd.g.re);
            sys.d[i] = vol * (s2 * nd.q.du - nd.g.du);
            sys.col[0][i] = 2.0 * vol * s2 * nd.q.re;
            sys.col[1][i] = src;
            if i + 1 < n {
                r += flux[i];
                scale += flux[i].abs();
                sys.d[i] += dflux_l[i];
                sys.du[i] = dflux_r[i];
                sys.col[1][i] -= flux[i];
            }
            if i > 0 {
                r -= flux[i - 1];
                scale += flux[i - 1].abs();
                sys.d[i] -= dflux_r[i - 1];
                sys.dl[i - 1] = -dflux_l[i - 1];
                sys.col[1][i] += flux[i - 1];
            }
            // Wall fluxes into the flow: slip work S s^ less wall dissipation.
            for (is_wall, k) in [(i == 0, kb), (i == n - 1, kt)] {
                if is_wall {
                    let on = problem.wall_flux;
                    let work = on * s2 * nd.sl.re / k.slip;
                    let diss = on * k.dissipation * nd.dd.re;
                    r += work - diss;
                    scale += work + diss;
                    sys.d[i] += on * (s2 * nd.sl.du / k.slip - k.dissipation * nd.dd.du);
                    sys.col[0][i] += 2.0 * work;
                }
            }
            sys.r[i] = r;
            sys.scale[i] = scale.max(f64::MIN_POSITIVE);
        }

        let speed_row = |ln_speed: f64| {
            let mut q = 0.0;
            let mut dw = vec![0.0; n];
            for (i, nd) in nodes.iter().enumerate() {
                let vol = weight(i, n) * dxi;
                q += vol * nd.q.re;
                dw[i] = vol * nd.q.du;
            }
            let q_bulk = q;
            q += nodes[0].sl.re / kb.slip + nodes[n - 1].sl.re / kt.slip;
            dw[0] += nodes[0].sl.du / kb.slip;
            dw[n - 1] += nodes[n - 1].sl.du / kt.slip;
            dw.iter_mut().for_each(|d| *d /= q);
            Row {
                r: (s * q).ln() - ln_speed,
                dw,
                d: [1.0, q_bulk / q],
            }
        };
        let solid_row = |ln_goal: f64, per_height: bool| {
            let mut sum = 0.0;
            let mut dw = vec![0.0; n];
            for (i, nd) in nodes.iter().enumerate() {
                sum += weight(i, n) * nd.v.re;
                dw[i] = weight(i, n) * nd.v.du;
            }
            dw.iter_mut().for_each(|d| *d /= sum);
            // Mean fraction sum / (n - 1), or solid height sum * dxi.
            let value = if per_height {
                sum / (n - 1) as f64
            } else {
                sum * dxi
            };
            Row {
                r: value.ln() - ln_goal,
                dw,
                d: [0.0, if per_height { 0.0 } else { 1.0 }],
            }
        };
        match problem.target {
            Target::Speed { ln_speed, .. } => sys.rows.push(speed_row(ln_speed)),
            Target::Mean { ln_mean, .. } => sys.rows.push(solid_row(ln_mean, true)),
            Target::SpeedInventory {
                ln_speed,
                ln_solid_height,
                ..
            } => {
                sys.rows.push(speed_row(ln_speed));
                sys.rows.push(solid_row(ln_solid_height, false));
            }
        }
        sys
    }

    /// Largest scaled residual (NaN if any is NaN, which `f64::max` would hide).
    fn error(&self) -> f64 {
        let nodes = self.r.iter().zip(&self.scale).map(|(r, s)| (r / s).abs());
        nodes
            .chain(self.rows.iter().map(|row| row.r.abs()))
            .fold(
                0.0,
                |m: f64, e| if e.is_nan() { f64::NAN } else { m.max(e) },
            )
    }

    /// Sum of squared scaled residuals, with the scales of `reference`.
    fn merit(&self, reference: &System) -> f64 {
        let nodes: f64 = self
            .r
            .iter()
            .zip(&reference.scale)
            .map(|(r, s)| (r / s).powi(2))
            .sum();
        nodes + self.rows.iter().map(|row| row.r * row.r).sum::<f64>()
    }

    /// Newton step: `(dw, [d ln S, d ln H])`, bordered elimination around the
    /// tridiagonal block.
    fn step(&self, extra: usize) -> Option<(Vec<f64>, [f64; 2])> {
        let lu = Tridiagonal::factor(&self.dl, &self.d, &self.du)?;
        let mut y0: Vec<f64> = self.r.iter().map(|r| -r).collect();
        lu.solve(&mut y0);
        let mut yc = [self.col[0].clone(), self.col[1].clone()];
        for y in yc.iter_mut().take(extra) {
            lu.solve(y);
        }
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let mut m = [[0.0; 2]; 2];
        let mut rhs = [0.0; 2];
        for (a, row) in self.rows.iter().enumerate() {
            for c in 0..extra {
                m[a][c] = row.d[c] - dot(&row.dw, &yc[c]);
            }
            rhs[a] = -row.r - dot(&row.dw, &y0);
        }
        let de = if extra == 1 {
            [rhs[0] / m[0][0], 0.0]
        } else {
            let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
            [
                (rhs[0] * m[1][1] - m[0][1] * rhs[1]) / det,
                (m[0][0] * rhs[1] - m[1][0] * rhs[0]) / det,
            ]
        };
        if !de.iter().all(|x| x.is_finite()) {
            return None;
        }
        for (i, y) in y0.iter_mut().enumerate() {
            for c in 0..extra {
                *y -= yc[c][i] * de[c];
            }
        }
        y0.iter().all(|x| x.is_finite()).then_some((y0, de))
    }
}

/// LU factors of a tridiagonal matrix with partial pivoting (LAPACK `dgttrf` layout).
struct Tridiagonal {
    dl: Vec<f64>,
    d: Vec<f64>,
    du: Vec<f64>,
    du2: Vec<f64>,
    swapped: Vec<bool>,
}

impl Tridiagonal {
    fn factor(dl: &[f64], d: &[f64], du: &[f64]) -> Option<Tridiagonal> {
        let n = d.len();
        let mut t = Tridiagonal {
            dl: dl.to_vec(),
            d: d.to_vec(),
            du: du.to_vec(),
            du2: vec![0.0; n.saturating_sub(2)],
            swapped: vec![false; n],
        };
        for i in 0..n - 1 {
            if t.d[i].abs() >= t.dl[i].abs() {
                if t.d[i] == 0.0 {
                    return None;
                }
                let fact = t.dl[i] / t.d[i];
                t.dl[i] = fact;
                t.d[i + 1] -= fact * t.du[i];
            } else {
                let fact = t.d[i] / t.dl[i];
                t.d[i] = t.dl[i];
                t.dl[i] = fact;
                let temp = t.du[i];
                t.du[i] = t.d[i + 1];
                t.d[i + 1] = temp - fact * t.d[i + 1];
                if i + 2 < n {
                    t.du2[i] = t.du[i + 1];
                    t.du[i + 1] *= -fact;
                }
                t.swapped[i] = true;
            }
        }
        (t.d[n - 1] != 0.0 && t.d.iter().all(|x| x.is_finite())).then_some(t)
    }

    fn solve(&self, b: &mut [f64]) {
        let n = self.d.len();
        for i in 0..n - 1 {
            if self.swapped[i] {
                let temp = b[i];
                b[i] = b[i + 1];
                b[i + 1] = temp - self.dl[i] * b[i];
            } else {
                b[i + 1] -= self.dl[i] * b[i];
            }
        }
        b[n - 1] /= self.d[n - 1];
        if n > 1 {
            b[n - 2] = (b[n - 2] - self.du[n - 2] * b[n - 1]) / self.d[n - 2];
        }
        for i in (0..n.saturating_sub(2)).rev() {
            b[i] = (b[i] - self.du[i] * b[i + 1] - self.du2[i] * b[i + 2]) / self.d[i];
        }
    }
}

/// Why a Newton run stopped without converging.
#[derive(Debug)]
enum Failure {
    /// The iterate ran into the packing limit.
    Packing,
    /// Anything else, with the last scaled residual.
    Stalled(f64),
}

/// Damped Newton from `x`, at most `max_iterations`.
fn newton(
    model: &ContinuumModel,
    problem: &Problem,
    mut x: Scaled,
    max_iterations: u32,
) -> Result<(Scaled, u32), Failure> {
    let extra = problem.target.extra();
    let mut sys = System::assemble(model, problem, &x);
    for iteration in 0..max_iterations {
        let err = sys.error();
        if !err.is_finite() {
            return Err(Failure::Stalled(err));
        }
        if err < TOLERANCE {
            return Ok((x, iteration));
        }
        let (dw, de) = sys.step(extra).ok_or(Failure::Stalled(err))?;
        let mut lambda = step_limit(&dw, &de);
        let merit = sys.merit(&sys);
        loop {
            let trial = x.moved(&problem.target, lambda, &dw, &de);
            let trial_sys = System::assemble(model, problem, &trial);
            let trial_merit = trial_sys.merit(&sys);
            if trial_merit.is_finite() && trial_merit <= (1.0 - 1e-4 * lambda) * merit {
                x = trial;
                sys = trial_sys;
                break;
            }
            lambda *= 0.5;
            if lambda < 1e-5 {
                if err < ROUND_OFF_TOLERANCE {
                    return Ok((x, iteration));
                }
                return Err(x.failure(err));
            }
        }
    }
    Err(x.failure(sys.error()))
}

/// Largest fraction of a Newton step that keeps every change within the step limits.
fn step_limit(dw: &[f64], de: &[f64; 2]) -> f64 {
    let biggest_w = dw.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    let biggest_ln = de.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    1.0f64
        .min(MAX_STEP_W / biggest_w)
        .min(MAX_STEP_LN / biggest_ln)
}

impl Scaled {
    /// `self + lambda (dw, de)`, within the clamps.
    fn moved(&self, target: &Target, lambda: f64, dw: &[f64], de: &[f64; 2]) -> Scaled {
        let ln_h = match target {
            // The film cannot be thinner than the packed inventory.
            Target::SpeedInventory { min_h, .. } => (self.ln_h + lambda * de[1]).max(min_h.ln()),
            _ => self.ln_h,
        };
        Scaled {
            w: self
                .w
                .iter()
                .zip(dw)
                .map(|(w, d)| (w + lambda * d).clamp(-W_CLAMP, W_CLAMP))
                .collect(),
            ln_s: self.ln_s + lambda * de[0],
            ln_h,
        }
    }

    fn failure(&self, err: f64) -> Failure {
        if self.w.iter().any(|&w| w > W_DENSE_LIMIT) {
            Failure::Packing
        } else {
            Failure::Stalled(err)
        }
    }
}

/// The uniform bed that matches the target and balances the energy budget with the wall
/// fluxes of `problem` (shear and wall work in, bulk and wall dissipation out): the cold
/// start. With adiabatic walls it is an exact solution.
fn uniform_guess(model: &ContinuumModel, problem: &Problem, n: usize) -> Scaled {
    let (kb, kt) = (model.bottom, model.top);
    let wall_slip = 1.0 / kb.slip + 1.0 / kt.slip;
    let on = problem.wall_flux;
    let wall_diss = on * (kb.dissipation + kt.dissipation);
    // Shear stress S^2 (h q + on sl/K) = h g + on K_e dd, and the scaled speed
    // S (h q + sl/K) with both slips.
    let balance = |nd: &Node, h: f64| {
        let s = ((h * nd.g.re + wall_diss * nd.dd.re) / (h * nd.q.re + on * nd.sl.re * wall_slip))
            .sqrt();
        (s, s * (h * nd.q.re + nd.sl.re * wall_slip))
    };
    let make = |w: f64, ln_s: f64, h: f64| Scaled {
        w: vec![w; n],
        ln_s,
        ln_h: h.ln(),
    };
    if let Target::Mean { ln_mean, h } = problem.target {
        let v = ln_mean.exp();
        let w = (v / (model.vmax - v)).ln();
        let (s, _) = balance(&model.node(w), h);
        return make(w, s.ln(), h);
    }
    let mut best = (f64::INFINITY, 0.0, 0.0, 0.0);
    let mut w = -12.0;
    while w <= W_DENSE_LIMIT {
        let nd = model.node(w);
        let (ln_speed, h) = match problem.target {
            Target::Speed { ln_speed, h } => (ln_speed, h),
            Target::SpeedInventory {
                ln_speed,
                ln_solid_height,
                min_h,
            } => (ln_speed, (ln_solid_height.exp() / nd.v.re).max(min_h)),
            Target::Mean { .. } => unreachable!("handled above"),
        };
        let (s, speed) = balance(&nd, h);
        let miss = (speed.ln() - ln_speed).abs();
        if miss < best.0 {
            best = (miss, w, s.ln(), h);
        }
        w += 0.25;
    }
    make(best.1, best.2, best.3)
}

fn fail(model: &ContinuumModel, target: &Target, failure: Failure) -> TwinError {
    TwinError::Continuum(match failure {
        Failure::Packing => format!(
            "no steady state below the maximum packing: the bed would have to pack beyond max_solid_fraction = {} to carry this load at this speed ({}){}",
            model.vmax,
            describe(target),
            if model.params.radial_distribution == RadialDistribution::CarnahanStarling {
                "; carnahan_starling's g0 stays finite at max_solid_fraction, so a bed there still needs a minimum speed (try lun_savage or sinclair_jackson)"
            } else {
                ""
            }
        ),
        Failure::Stalled(err) => format!(
            "no steady state found ({}); Newton stalled at scaled residual {err:.2e}",
            describe(target)
        ),
    })
}

fn describe(target: &Target) -> String {
    match *target {
        Target::Speed { ln_speed, h } => {
            format!("U / sqrt(P / rho) = {:.4}, H / D = {h:.3}", ln_speed.exp())
        }
        Target::Mean { ln_mean, h } => {
            format!("mean solid fraction {:.4}, H / D = {h:.3}", ln_mean.exp())
        }
        Target::SpeedInventory {
            ln_speed,
            ln_solid_height,
            ..
        } => format!(
            "U / sqrt(P / rho) = {:.4}, solid height / D = {:.4}",
            ln_speed.exp(),
            ln_solid_height.exp()
        ),
    }
}

/// Checks a converged state: packing beyond what the variable resolves is reported.
fn accept(
    model: &ContinuumModel,
    target: &Target,
    x: Scaled,
    iterations: u32,
) -> Result<(Scaled, u32), TwinError> {
    if x.w.iter().any(|&w| w > W_DENSE_LIMIT) {
        return Err(fail(model, target, Failure::Packing));
    }
    Ok((x, iterations))
}

/// Cold solve: Newton from the uniform bed; failing that, the wall homotopy (walls
/// switched on gradually from adiabatic, whose solution is the uniform bed); failing
/// that, continuation in the scaled speed (or the mean solid fraction) from a moderate
/// state.
pub(crate) fn solve_cold(model: &ContinuumModel, case: &Case) -> Result<(Scaled, u32), TwinError> {
    let n = model.params.grid_points as usize;
    let target = case.target;
    let real = Problem::real(target);
    let direct = match newton(model, &real, uniform_guess(model, &real, n), MAX_ITERATIONS) {
        Ok((x, it)) => return accept(model, &target, x, it),
        Err(f) => f,
    };
    let adiabatic = Problem {
        target,
        wall_flux: 0.0,
    };
    let homotopy = newton(
        model,
        &adiabatic,
        uniform_guess(model, &adiabatic, n),
        MAX_ITERATIONS,
    )
    .and_then(|start| {
        continuation(model, start, 0.0, 1.0, |on| Problem {
            target,
            wall_flux: on,
        })
    });
    if let Ok((x, it)) = homotopy {
        return accept(model, &target, x, it);
    }
    let easy_parameter = match target {
        Target::Mean { .. } => 0.45f64.min(0.7 * model.vmax).ln(),
        _ => 0.0,
    };
    let easy = Problem::real(target.with_parameter(easy_parameter));
    let continued =
        newton(model, &easy, uniform_guess(model, &easy, n), MAX_ITERATIONS).and_then(|start| {
            continuation(model, start, easy_parameter, target.parameter(), |p| {
                Problem::real(target.with_parameter(p))
            })
        });
    match continued {
        Ok((x, it)) => accept(model, &target, x, it),
        Err(_) => Err(fail(model, &target, direct)),
    }
}

/// Natural-parameter continuation of a converged `start` at parameter `from` to `to`
/// along `path`, with adaptive steps.
fn continuation(
    model: &ContinuumModel,
    start: (Scaled, u32),
    from: f64,
    to: f64,
    path: impl Fn(f64) -> Problem,
) -> Result<(Scaled, u32), Failure> {
    let (mut x, mut total) = start;
    let mut at = from;
    let mut step = (to - from).clamp(-0.5, 0.5);
    while at != to {
        let next = if (to - at).abs() <= step.abs() {
            to
        } else {
            at + step
        };
        match newton(model, &path(next), x.clone(), MAX_ITERATIONS) {
            Ok((y, it)) => {
                x = y;
                total += it;
                at = next;
                step *= 1.5;
            }
            Err(f) => {
                step *= 0.5;
                if step.abs() < 1e-3 {
                    return Err(f);
                }
            }
        }
    }
    Ok((x, total))
}

/// Warm solve from a previous state; cold if the grids differ or the warm start fails.
pub(crate) fn solve_warm(
    model: &ContinuumModel,
    case: &Case,
    previous: &Scaled,
) -> Result<(Scaled, u32), TwinError> {
    let n = model.params.grid_points as usize;
    if previous.w.len() == n {
        let mut start = previous.clone();
        if let Some(h) = case.target.fixed_h() {
            start.ln_h = h.ln();
        }
        if let Ok((x, it)) = newton(model, &Problem::real(case.target), start, MAX_ITERATIONS) {
            return accept(model, &case.target, x, it);
        }
    }
    solve_cold(model, case)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::continuum::ContinuumParams;

    fn model() -> ContinuumModel {
        let mut p = ContinuumParams {
            grid_points: 9,
            ..ContinuumParams::default()
        };
        // Unequal walls so that no symmetry hides a wrong sign.
        p.top_wall.roughness = 0.8;
        p.top_wall.restitution = 0.7;
        ContinuumModel::new(p).unwrap()
    }

    /// A non-uniform iterate far from any solution.
    fn iterate() -> Scaled {
        Scaled {
            w: (0..9)
                .map(|i| 0.5 + 0.4 * i as f64 - 0.05 * (i * i) as f64)
                .collect(),
            ln_s: -1.1,
            ln_h: 5.0f64.ln(),
        }
    }

    /// Every Jacobian entry against a central difference of the residuals, in all posings.
    #[test]
    fn jacobian_matches_finite_differences() {
        let m = model();
        let targets = [
            Target::Speed {
                ln_speed: 0.3,
                h: 5.0,
            },
            Target::Mean {
                ln_mean: 0.5f64.ln(),
                h: 5.0,
            },
            Target::SpeedInventory {
                ln_speed: 0.3,
                ln_solid_height: 2.5f64.ln(),
                min_h: 2.0,
            },
        ];
        for target in targets {
            // Part of the wall fluxes on, as on the homotopy path.
            let problem = Problem {
                target,
                wall_flux: 0.7,
            };
            let x = iterate();
            let sys = System::assemble(&m, &problem, &x);
            let n = x.w.len();
            let residuals = |x: &Scaled| {
                let s = System::assemble(&m, &problem, x);
                let mut r = s.r.clone();
                r.extend(s.rows.iter().map(|row| row.r));
                r
            };
            let check = |j: usize, perturb: &dyn Fn(&mut Scaled, f64)| {
                let h = 1e-6;
                let (mut xp, mut xm) = (x.clone(), x.clone());
                perturb(&mut xp, h);
                perturb(&mut xm, -h);
                let (rp, rm) = (residuals(&xp), residuals(&xm));
                for i in 0..rp.len() {
                    let fd = (rp[i] - rm[i]) / (2.0 * h);
                    let an = if i < n {
                        match j {
                            _ if j == n => sys.col[0][i],
                            _ if j == n + 1 => sys.col[1][i],
                            _ if j == i => sys.d[i],
                            _ if j + 1 == i => sys.dl[j],
                            _ if j == i + 1 => sys.du[i],
                            _ => 0.0,
                        }
                    } else {
                        let row = &sys.rows[i - n];
                        if j < n {
                            row.dw[j]
                        } else {
                            row.d[j - n]
                        }
                    };
                    let scale = if i < n { sys.scale[i] } else { 1.0 };
                    assert!(
                        (an - fd).abs() <= 1e-6 * scale.max(an.abs()),
                        "{target:?}: d r{i} / d x{j}: analytic {an}, finite difference {fd}"
                    );
                }
            };
            for j in 0..n {
                check(j, &|x, h| x.w[j] += h);
            }
            check(n, &|x, h| x.ln_s += h);
            if target.extra() == 2 {
                check(n + 1, &|x, h| x.ln_h += h);
            }
        }
    }

    /// The wall homotopy and the speed continuation reach the state of the direct solve,
    /// and the adiabatic start is exact.
    #[test]
    fn homotopy_and_continuation_agree_with_direct_newton() {
        let m = model();
        for target in [
            Target::Speed {
                ln_speed: 1.0,
                h: 8.0,
            },
            Target::Mean {
                ln_mean: 0.62f64.ln(),
                h: 8.0,
            },
        ] {
            let real = Problem::real(target);
            let (direct, _) =
                newton(&m, &real, uniform_guess(&m, &real, 9), MAX_ITERATIONS).unwrap();
            let adiabatic = Problem {
                target,
                wall_flux: 0.0,
            };
            let uniform = uniform_guess(&m, &adiabatic, 9);
            let exact = System::assemble(&m, &adiabatic, &uniform);
            assert!(exact
                .r
                .iter()
                .zip(&exact.scale)
                .all(|(r, s)| (r / s).abs() < 1e-12));
            let start = newton(&m, &adiabatic, uniform, MAX_ITERATIONS).unwrap();
            let (walls_on, _) = continuation(&m, start, 0.0, 1.0, |on| Problem {
                target,
                wall_flux: on,
            })
            .unwrap();
            let from = match target {
                Target::Mean { .. } => 0.45f64.ln(),
                _ => 0.3,
            };
            let easy = Problem::real(target.with_parameter(from));
            let start = newton(&m, &easy, uniform_guess(&m, &easy, 9), MAX_ITERATIONS).unwrap();
            let (continued, _) = continuation(&m, start, from, target.parameter(), |p| {
                Problem::real(target.with_parameter(p))
            })
            .unwrap();
            for x in [&walls_on, &continued] {
                for (a, b) in direct.w.iter().zip(&x.w) {
                    assert!((a - b).abs() < 1e-8, "{a} vs {b}");
                }
                assert!((direct.ln_s - x.ln_s).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn pivoting_tridiagonal_solves() {
        // Zero leading diagonal forces a row swap.
        let dl = [1.0, 2.0, -1.0, 0.5];
        let d = [0.0, 1.0, 4.0, -2.0, 3.0];
        let du = [2.0, -1.0, 1.0, 1.0];
        let x = [1.0, -2.0, 0.5, 3.0, -1.0];
        let mut b = [0.0; 5];
        for i in 0..5 {
            b[i] = d[i] * x[i];
            if i > 0 {
                b[i] += dl[i - 1] * x[i - 1];
            }
            if i < 4 {
                b[i] += du[i] * x[i + 1];
            }
        }
        let lu = Tridiagonal::factor(&dl, &d, &du).unwrap();
        lu.solve(&mut b);
        for i in 0..5 {
            assert!((b[i] - x[i]).abs() < 1e-12, "{b:?}");
        }
    }
}
