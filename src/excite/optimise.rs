//! The search: coefficients ↔ a normalised vector, the repair into the limits, the cost, and
//! Nelder–Mead (module docs of [`super`]).

use super::{
    check_options, collisions, condition_number, config, joint_boxes, rng, shape_link,
    Conditioning, ExciteError, ExciteOptions, FourierTrajectory, Initial, JointBox,
    SampledTrajectory, SAMPLE_HZ,
};
use crate::dynamics::params::{BaseParameters, ParamMap};
use crate::dynamics::{forward_kinematics, Workspace};
use crate::geometry::{RobotGeometry, SelfCollision, ShapePair};
use crate::model::Model;
use nalgebra::DMatrix;
use std::f64::consts::PI;

/// What [`design`] found.
#[derive(Clone, Debug)]
pub struct Design {
    /// The optimised trajectory.
    pub trajectory: FourierTrajectory,
    /// The initial guess (after fitting into the limits).
    pub initial: FourierTrajectory,
    /// Condition number of the base regressor stacked over the optimised trajectory's 1 kHz
    /// samples.
    pub condition: f64,
    /// The same for the initial guess.
    pub initial_condition: f64,
    /// Base parameters (columns of the regressor).
    pub base_parameters: usize,
    /// Cost evaluations spent.
    pub evaluations: usize,
    /// Whether self-collision was checked (the model has collision geometry).
    pub collision_checked: bool,
    /// Shape pairs tested for self-collision.
    pub collision_pairs: usize,
}

/// Penalty added to `log10 cond` for a configuration in self-collision: above any condition
/// number, so the search never trades a collision for conditioning.
const COLLISION_PENALTY: f64 = 20.0;

/// Clearance (m) below which a shape pair adds a penalty growing with the shortfall (one decade
/// of condition number per clearance short, at one check time). A hard rejection of overlaps
/// alone leaves Nelder–Mead a cliff it creeps along; the continuous shortfall lets it slide
/// along the boundary (measured on the Panda: README, "Excitation design"), and keeps the
/// optimum a little clear of contact between the check times.
const CLEARANCE: f64 = 0.01;

/// Cost of a singular regressor (`log10` of an infinite condition number).
const SINGULAR_COST: f64 = 18.0;

/// Collision checks per period in the search (every 0.1 s at the default 10 s period); each
/// run's result is checked at every 1 kHz row of a period, and rows found colliding there join
/// the search's checks (one per 5 ms) before the search goes on from that result.
const COLLISION_CHECKS: usize = 100;

/// Times a run's result may be searched on with the 1 kHz rows it collides at added to the
/// checks; a result still colliding after them is dropped.
const COLLISION_ROUNDS: usize = 3;

/// Points per period at which the limits are enforced during the search (5 ms at the default
/// 10 s period; the margin of [`Problem::decode`] covers the peaks between them, and the written
/// 1 kHz rows are checked again).
const LIMIT_GRID: usize = 2000;

/// Random candidates drawn per restart before the search: the best one starts it if it beats
/// the initial guess.
const CANDIDATES: usize = 30;

/// The problem: the model, boxes, and precomputed harmonic tables on the limit grid.
struct Problem<'a> {
    model: &'a Model,
    boxes: Vec<JointBox>,
    harmonics: usize,
    base_hz: f64,
    /// `sin(l ω t_k)`, `cos(l ω t_k)` on the limit grid (harmonic-major).
    grid_sin: Vec<f64>,
    grid_cos: Vec<f64>,
    grid: usize,
    /// Times of the regressor samples and of the collision checks within one period.
    sample_t: Vec<f64>,
    check_t: Vec<f64>,
    cond: Conditioning,
    collision: Option<(&'a RobotGeometry, SelfCollision, Workspace, Vec<ShapePair>)>,
    evaluations: usize,
}

impl<'a> Problem<'a> {
    fn dim_per_joint(&self) -> usize {
        1 + 2 * (self.harmonics - 1)
    }

    fn dim(&self) -> usize {
        self.model.dof() * self.dim_per_joint()
    }

    /// The trajectory of `x`, every joint scaled into its box; also returns `x` repaired (the
    /// vector that decodes to the same trajectory without scaling).
    fn decode(&self, x: &[f64]) -> (FourierTrajectory, Vec<f64>) {
        let (n, nh, d) = (self.model.dof(), self.harmonics, self.dim_per_joint());
        let w = 2.0 * PI * self.base_hz;
        let mut tr = FourierTrajectory {
            base_hz: self.base_hz,
            offset: vec![0.0; n],
            a: DMatrix::zeros(n, nh),
            b: DMatrix::zeros(n, nh),
        };
        let mut repaired = x.to_vec();
        for (j, bx) in self.boxes.iter().enumerate() {
            let xj = &x[j * d..(j + 1) * d];
            let v = bx.velocity;
            let (mut sa, mut sb) = (0.0, 0.0);
            for l in 1..nh {
                let (a, b) = (xj[l] * v, xj[nh - 1 + l] * v);
                tr.a[(j, l)] = a;
                tr.b[(j, l)] = b;
                sa += a;
                sb += (l + 1) as f64 * b;
            }
            tr.a[(j, 0)] = -sa;
            tr.b[(j, 0)] = -sb;
            // extremes of the oscillation g = q - c, of q̇ and q̈ on the grid
            let (mut gmin, mut gmax, mut vmax, mut amax) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
            for k in 0..self.grid {
                let (mut g, mut vel, mut acc) = (0.0, 0.0, 0.0);
                for l in 0..nh {
                    let wl = w * (l + 1) as f64;
                    let (s, c) = (
                        self.grid_sin[l * self.grid + k],
                        self.grid_cos[l * self.grid + k],
                    );
                    let (a, b) = (tr.a[(j, l)], tr.b[(j, l)]);
                    g += (a * s + b * (1.0 - c)) / wl;
                    vel += a * c + b * s;
                    acc += wl * (b * c - a * s);
                }
                gmin = gmin.min(g);
                gmax = gmax.max(g);
                vmax = vmax.max(vel.abs());
                amax = amax.max(acc.abs());
            }
            // a hair inside, so that samples between grid points stay within too
            let margin = 1.0 - 1e-3;
            let mut scale = 1.0f64;
            if vmax > 0.0 {
                scale = scale.min(margin * v / vmax);
            }
            if amax > 0.0 && bx.acceleration.is_finite() {
                scale = scale.min(margin * bx.acceleration / amax);
            }
            if gmax > gmin {
                scale = scale.min(margin * (bx.upper - bx.lower) / (gmax - gmin));
            }
            for l in 0..nh {
                tr.a[(j, l)] *= scale;
                tr.b[(j, l)] *= scale;
            }
            for xv in &mut repaired[j * d + 1..(j + 1) * d] {
                *xv *= scale;
            }
            let (mid, half) = ((bx.upper + bx.lower) / 2.0, (bx.upper - bx.lower) / 2.0);
            // the same margin on the offset's interval (it is at least (1 - margin)·range wide)
            let inset = 0.5 * (1.0 - margin) * (bx.upper - bx.lower);
            let (lo, hi) = (
                bx.lower - scale * gmin + inset,
                bx.upper - scale * gmax - inset,
            );
            let c = (mid + xj[0] * half).clamp(lo.min(hi), hi.max(lo));
            tr.offset[j] = c;
            repaired[j * d] = if half > 0.0 { (c - mid) / half } else { 0.0 };
        }
        (tr, repaired)
    }

    /// `log10 cond` of the regressor over one period's samples, plus the collision penalties:
    /// the clearance shortfall (continuous: 1 per [`CLEARANCE`] short at one check time) and,
    /// where shapes overlap, [`COLLISION_PENALTY`].
    fn cost(&mut self, x: &[f64]) -> f64 {
        self.evaluations += 1;
        let (tr, _) = self.decode(x);
        let n = self.model.dof();
        let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut penalty = 0.0;
        if let Some((geo, checker, ws, hits)) = &mut self.collision {
            let mut count = 0;
            let mut short = 0.0;
            for &t in &self.check_t {
                tr.eval(t, &mut q, &mut qd, &mut qdd);
                forward_kinematics(self.model, ws, &q);
                short += checker.shortfall(geo, ws, CLEARANCE, hits) / CLEARANCE;
                count += usize::from(!hits.is_empty());
            }
            if count > 0 {
                penalty = COLLISION_PENALTY + count as f64 / self.check_t.len() as f64;
            }
            penalty += short;
        }
        self.cond.clear();
        for &t in &self.sample_t {
            tr.eval(t, &mut q, &mut qd, &mut qdd);
            self.cond.add(self.model, &q, &qd, &qdd);
        }
        let c = self.cond.condition();
        let log_c = if c.is_finite() {
            c.log10()
        } else {
            SINGULAR_COST
        };
        log_c + penalty
    }

    /// The first collision along one period at the search's check times, if any.
    fn first_collision(&mut self, x: &[f64]) -> Option<(f64, ShapePair)> {
        let (tr, _) = self.decode(x);
        let (geo, checker, ws, hits) = self.collision.as_mut()?;
        let n = self.model.dof();
        let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for &t in &self.check_t {
            tr.eval(t, &mut q, &mut qd, &mut qdd);
            forward_kinematics(self.model, ws, &q);
            checker.colliding(geo, ws, hits);
            if let Some(p) = hits.first() {
                return Some((t, *p));
            }
        }
        None
    }
}

/// The initial vector: a Schroeder-phased multi-sine (equal amplitudes, phases
/// `−π l(l−1)/N` shifted per joint) or uniform random coefficients, with every joint mid-range.
fn initial_vector(n: usize, nh: usize, initial: Initial) -> Vec<f64> {
    let d = 1 + 2 * (nh - 1);
    let mut x = vec![0.0; n * d];
    match initial {
        Initial::MultiSine => {
            for j in 0..n {
                for l in 1..nh {
                    let h = (l + 1) as f64;
                    let phase = -PI * h * (h - 1.0) / nh as f64 + 2.0 * PI * j as f64 / n as f64;
                    x[j * d + l] = phase.cos();
                    x[j * d + nh - 1 + l] = phase.sin();
                }
            }
        }
        Initial::Random(seed) => {
            let mut r = rng(seed);
            for (i, v) in x.iter_mut().enumerate() {
                *v = if i % d == 0 {
                    r.uniform(-0.5, 0.5)
                } else {
                    r.uniform(-1.0, 1.0)
                };
            }
        }
    }
    x
}

/// Nelder–Mead with the adaptive coefficients of Gao & Han (2012) (reflection 1, expansion
/// `1 + 2/d`, contraction `0.75 − 1/(2d)`, shrink `1 − 1/d`), from a simplex of `x0` and `x0`
/// stepped by `step[i]` along each axis. Returns the best vertex and its cost.
fn nelder_mead(
    f: &mut dyn FnMut(&[f64]) -> f64,
    x0: &[f64],
    step: &[f64],
    budget: usize,
) -> (Vec<f64>, f64) {
    let d = x0.len();
    let df = d as f64;
    let (alpha, gamma, rho, sigma) = (1.0, 1.0 + 2.0 / df, 0.75 - 0.5 / df, 1.0 - 1.0 / df);
    let mut simplex: Vec<Vec<f64>> = Vec::with_capacity(d + 1);
    simplex.push(x0.to_vec());
    for i in 0..d {
        let mut v = x0.to_vec();
        v[i] += step[i];
        simplex.push(v);
    }
    let mut fv: Vec<f64> = simplex.iter().map(|v| f(v)).collect();
    let mut used = d + 1;
    let mut order: Vec<usize> = (0..=d).collect();
    let mut centroid = vec![0.0; d];
    let point = |c: &[f64], w: &[f64], t: f64| -> Vec<f64> {
        c.iter().zip(w).map(|(c, w)| c + t * (w - c)).collect()
    };
    while used < budget {
        order.sort_by(|&a, &b| fv[a].total_cmp(&fv[b]));
        let (best, worst, second) = (order[0], order[d], order[d - 1]);
        if (fv[worst] - fv[best]).abs() < 1e-10 {
            break;
        }
        centroid.fill(0.0);
        for &i in &order[..d] {
            for (c, x) in centroid.iter_mut().zip(&simplex[i]) {
                *c += x / df;
            }
        }
        let xr = point(&centroid, &simplex[worst], -alpha);
        let fr = f(&xr);
        used += 1;
        if fr < fv[best] {
            let xe = point(&centroid, &simplex[worst], -gamma);
            let fe = f(&xe);
            used += 1;
            if fe < fr {
                simplex[worst] = xe;
                fv[worst] = fe;
            } else {
                simplex[worst] = xr;
                fv[worst] = fr;
            }
        } else if fr < fv[second] {
            simplex[worst] = xr;
            fv[worst] = fr;
        } else {
            let (xc, fc) = if fr < fv[worst] {
                let xc = point(&centroid, &xr, rho);
                let fc = f(&xc);
                (xc, fc)
            } else {
                let xc = point(&centroid, &simplex[worst], rho);
                let fc = f(&xc);
                (xc, fc)
            };
            used += 1;
            if fc < fv[worst].min(fr) {
                simplex[worst] = xc;
                fv[worst] = fc;
            } else {
                let xb = simplex[best].clone();
                for &i in &order[1..] {
                    simplex[i] = point(&xb, &simplex[i], sigma);
                    fv[i] = f(&simplex[i]);
                }
                used += d;
            }
        }
    }
    let best = (0..=d)
        .min_by(|&a, &b| fv[a].total_cmp(&fv[b]))
        .unwrap_or(0);
    (simplex[best].clone(), fv[best])
}

/// One sweep of block-coordinate Nelder–Mead: each joint's coefficients in turn (the others
/// held), `budget / joints` evaluations each, then the whole vector with what is left over. In
/// 60-odd dimensions a single simplex creeps; nine at a time it converges (measured on the
/// Panda: README, "Excitation design").
fn block_search(p: &mut Problem, x0: &[f64], step: &[f64], budget: usize) -> (Vec<f64>, f64) {
    let (n, d) = (p.model.dof(), p.dim_per_joint());
    let mut x = x0.to_vec();
    let mut fx = p.cost(&x);
    let per_block = (budget / (n + 1)).max(2 * d + 2);
    for j in 0..n {
        let range = j * d..(j + 1) * d;
        let mut full = x.clone();
        let (xj, fj) = nelder_mead(
            &mut |v| {
                full[range.clone()].copy_from_slice(v);
                p.cost(&full)
            },
            &x[range.clone()],
            &step[range.clone()],
            per_block,
        );
        if fj < fx {
            x[range].copy_from_slice(&xj);
            fx = fj;
        }
    }
    let (xa, fa) = nelder_mead(&mut |v| p.cost(v), &x, step, per_block);
    if fa < fx {
        (xa, fa)
    } else {
        (x, fx)
    }
}

/// Designs an exciting trajectory for `model` (module docs of [`super`]); with `geometry`, free
/// of self-collision on it.
///
/// # Errors
/// [`ExciteError::Config`] for a bad option (naming the flag, including a model too large for the
/// base-parameter analysis); [`ExciteError::Collision`] when no collision-free start is found.
pub fn design(
    model: &Model,
    geometry: Option<&RobotGeometry>,
    opts: &ExciteOptions,
) -> Result<Design, ExciteError> {
    check_options(opts)?;
    let base =
        BaseParameters::compute(model, opts.seed).map_err(|e| config("--urdf", e.to_string()))?;
    let map: ParamMap = base.map;
    let (n, nh) = (model.dof(), opts.harmonics);
    let period = 1.0 / opts.base_hz;
    let grid = LIMIT_GRID;
    let w = 2.0 * PI * opts.base_hz;
    let (mut grid_sin, mut grid_cos) =
        (Vec::with_capacity(nh * grid), Vec::with_capacity(nh * grid));
    for l in 0..nh {
        for k in 0..grid {
            let (s, c) = (w * (l + 1) as f64 * period * k as f64 / grid as f64).sin_cos();
            grid_sin.push(s);
            grid_cos.push(c);
        }
    }
    let times = |count: usize| -> Vec<f64> {
        (0..count)
            .map(|k| period * k as f64 / count as f64)
            .collect()
    };
    let collision = geometry
        .filter(|g| !g.base().is_empty() || g.bodies().iter().any(|b| !b.is_empty()))
        .map(|g| {
            (
                g,
                SelfCollision::new(model, g),
                Workspace::new(model),
                Vec::new(),
            )
        });
    let collision_pairs = collision.as_ref().map_or(0, |c| c.1.pairs().len());
    let mut p = Problem {
        model,
        boxes: joint_boxes(model, opts),
        harmonics: nh,
        base_hz: opts.base_hz,
        grid_sin,
        grid_cos,
        grid,
        sample_t: times(opts.samples),
        check_t: times(COLLISION_CHECKS),
        cond: Conditioning::new(model, map.clone()),
        collision,
        evaluations: 0,
    };
    // the initial guess, fitted into the limits, then shrunk until it is collision-free
    let (_, mut x0) = p.decode(&initial_vector(n, nh, opts.initial));
    for attempt in 0..=20 {
        let Some((t, pair)) = p.first_collision(&x0) else {
            break;
        };
        if attempt == 20 {
            let geo = geometry.expect("collision implies geometry");
            return Err(ExciteError::Collision {
                t,
                a: shape_link(geo, pair.a),
                b: shape_link(geo, pair.b),
            });
        }
        // smaller harmonics about a start nearer the middle of the range
        for v in x0.iter_mut() {
            *v *= 0.8;
        }
    }
    let initial = p.decode(&x0).0;
    let mut best = x0.clone();
    let mut best_cost = p.cost(&best);
    let mut r = rng(opts.seed);
    let runs = if opts.evaluations > 0 {
        opts.restarts.max(1)
    } else {
        0
    };
    let period_check = |p: &Problem, x: &[f64]| -> Vec<f64> {
        let Some((geo, checker, _, _)) = &p.collision else {
            return Vec::new();
        };
        let rows = p.decode(x).0.sample(period, SAMPLE_HZ);
        let mut times: Vec<f64> = Vec::new();
        for (t, _) in collisions(model, geo, checker, &rows) {
            if times.last().is_none_or(|&l| t - l >= 0.005) {
                times.push(t);
            }
        }
        times
    };
    for run in 0..runs {
        // first run: axis steps of 0.25; restarts: random signs and sizes around the best
        let step: Vec<f64> = (0..p.dim())
            .map(|_| {
                if run == 0 {
                    0.25
                } else {
                    let s = r.uniform(0.1, 0.3);
                    if r.next_f64() < 0.5 {
                        -s
                    } else {
                        s
                    }
                }
            })
            .collect();
        // a few random candidates (fitted into the limits, collision-penalised like any
        // point): the landscape is wide, the best of them may start lower than `best`
        let mut start = best.clone();
        let mut start_cost = best_cost;
        for k in 0..CANDIDATES {
            let seed = opts
                .seed
                .wrapping_mul(1_000_003)
                .wrapping_add((run * CANDIDATES + k) as u64);
            let (_, cand) = p.decode(&initial_vector(n, nh, Initial::Random(seed)));
            let c = p.cost(&cand);
            if c < start_cost {
                (start, start_cost) = (cand, c);
            }
        }
        let (mut x, mut c) = block_search(&mut p, &start, &step, opts.evaluations);
        // the search checked collisions at its check times only: add the 1 kHz rows of one
        // period that collide and search on from there (small steps: the result is near a
        // better point than any restart)
        let mut free = false;
        for _ in 0..COLLISION_ROUNDS {
            let hits = period_check(&p, &x);
            if hits.is_empty() {
                free = true;
                break;
            }
            p.check_t.extend(hits);
            // the new check times may add clearance shortfall to the best point too
            best_cost = p.cost(&best);
            let small: Vec<f64> = step.iter().map(|s| 0.2 * s).collect();
            (x, c) = block_search(&mut p, &x, &small, opts.evaluations / 2);
        }
        if free && c < best_cost {
            best = p.decode(&x).1;
            best_cost = c;
        }
    }
    let trajectory = p.decode(&best).0;
    let sampled =
        |t: &FourierTrajectory| -> SampledTrajectory { t.sample(opts.duration, SAMPLE_HZ) };
    let (traj_s, init_s) = (sampled(&trajectory), sampled(&initial));
    let mut design = Design {
        condition: condition_number(model, &map, &traj_s),
        initial_condition: condition_number(model, &map, &init_s),
        trajectory,
        initial,
        base_parameters: map.len(),
        evaluations: p.evaluations,
        collision_checked: p.collision.is_some(),
        collision_pairs,
    };
    // after the last round, the initial guess if the optimum still collides between the checks
    if let Some((geo, checker, _, _)) = &p.collision {
        if !collisions(model, geo, checker, &traj_s).is_empty() {
            design.trajectory = design.initial.clone();
            design.condition = design.initial_condition;
        }
    }
    Ok(design)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quadratic(x: &[f64]) -> f64 {
        x.iter()
            .enumerate()
            .map(|(i, v)| (i + 1) as f64 * (v - 0.5).powi(2))
            .sum()
    }

    #[test]
    fn nelder_mead_finds_a_quadratic_minimum() {
        let (x, f) = nelder_mead(&mut |x| quadratic(x), &[0.0; 4], &[0.3; 4], 4000);
        assert!(f < 1e-8, "f = {f}");
        for v in x {
            assert!((v - 0.5).abs() < 1e-3, "{v}");
        }
    }
}
