//! Where the formation puts the agents: the two spots r(t) + f_p,i(t) that come closest during
//! the law phase. A formation whose spots are closer than the separation filter's
//! `min_distance` cannot be reached with the filter on (`cfbridge check` says so).

use nalgebra::Vector3;

use super::Mission;
use crate::law::Shape;
use crate::separation::scaled;

/// Spacing of the time samples, s (finer for fast rotating or scaling shapes).
pub const SPOT_STEP: f64 = 0.05;
/// Largest turn of a rotating shape between two samples, degrees.
const MAX_TURN_DEG: f64 = 0.5;
/// Samples per period of a scaling shape, at least.
const SAMPLES_PER_PERIOD: f64 = 720.0;
/// Most time samples taken (a longer horizon is sampled more coarsely).
const MAX_SAMPLES: usize = 20_000;

/// Length of `d` as the separation filter measures it.
fn scaled_norm(d: &Vector3<f64>, z_scale: f64) -> f64 {
    scaled(d, z_scale).norm()
}

/// The two agents whose formation spots come closest during the law phase: `(i, j, t,
/// distance)` with `i < j` (drone indices), `t` the law-phase time (s) and the distance
/// measured as the separation filter does, sqrt(dx^2 + dy^2 + (dz / z_scale)^2), with the
/// mission's `separation.z_scale`. None with fewer than two agents.
///
/// Every spot shares r(t), so only the shape moves spots relative to each other: a constant
/// shape is looked at once (t = 0, the distances hold at every time); a rotating or scaling
/// shape is sampled over one period (or the whole law phase, if shorter) every
/// [`SPOT_STEP`] s, at most 0.5 degrees of turn or 1/720 of a period apart, and the closest
/// sample is refined between its neighbours.
pub fn closest_spots(mission: &Mission) -> Option<(usize, usize, f64, f64)> {
    let law = &mission.law;
    let n = law.drones();
    if n < 2 {
        return None;
    }
    let z_scale = mission.separation.z_scale;
    let dist =
        |i: usize, j: usize, t: f64| scaled_norm(&(law.spot(i, t) - law.spot(j, t)), z_scale);
    let times = sample_times(law.shape(), law.reference().duration());
    // When every distance changes by the same factor over time, the closest pair at t = 0 is
    // the closest pair at every time: find it once, then follow it.
    let same_order = keeps_pair_order(law.shape(), z_scale);
    let pair_times = if same_order { &times[..1] } else { &times[..] };
    let mut best: Option<(usize, usize, usize, f64)> = None;
    for (k, &t) in pair_times.iter().enumerate() {
        let spots: Vec<Vector3<f64>> = (0..n).map(|i| law.spot(i, t)).collect();
        for i in 0..n {
            for j in i + 1..n {
                let d = scaled_norm(&(spots[i] - spots[j]), z_scale);
                if best.is_none_or(|b| d < b.3) {
                    best = Some((i, j, k, d));
                }
            }
        }
    }
    let (i, j, mut k, mut d) = best?;
    if same_order {
        for (kk, &t) in times.iter().enumerate().skip(1) {
            let dd = dist(i, j, t);
            if dd < d {
                (k, d) = (kk, dd);
            }
        }
    }
    let mut t = times[k];
    if times.len() > 1 {
        let (lo, hi) = (
            times[k.saturating_sub(1)],
            times[(k + 1).min(times.len() - 1)],
        );
        let (tt, dd) = golden_min(|t| dist(i, j, t), lo, hi);
        if dd < d {
            (t, d) = (tt, dd);
        }
    }
    Some((i, j, t, d))
}

/// True when the shape scales every pair's distance by one common factor at each time.
fn keeps_pair_order(shape: &Shape, z_scale: f64) -> bool {
    match *shape {
        Shape::Constant | Shape::Scaling { .. } => true,
        Shape::Rotating { rate_deg_s, axis } => {
            rate_deg_s == 0.0 || z_scale == 1.0 || (axis[0] == 0.0 && axis[1] == 0.0)
        }
    }
}

/// The law-phase times to look at, 0 first, in order.
fn sample_times(shape: &Shape, duration: f64) -> Vec<f64> {
    let duration = if duration.is_finite() {
        duration.max(0.0)
    } else {
        0.0
    };
    let (horizon, dt) = match *shape {
        Shape::Rotating { rate_deg_s, .. } if rate_deg_s != 0.0 => {
            let r = rate_deg_s.abs();
            (duration.min(360.0 / r), SPOT_STEP.min(MAX_TURN_DEG / r))
        }
        Shape::Scaling {
            amplitude,
            period_s,
        } if amplitude != 0.0 => (
            duration.min(period_s),
            SPOT_STEP.min(period_s / SAMPLES_PER_PERIOD),
        ),
        _ => (0.0, SPOT_STEP),
    };
    if !(horizon > 0.0 && dt > 0.0) {
        return vec![0.0];
    }
    let k = ((horizon / dt).ceil().min(MAX_SAMPLES as f64) as usize).max(1);
    (0..=k).map(|s| horizon * s as f64 / k as f64).collect()
}

/// A minimum of `f` on `[lo, hi]` by golden-section search: (t, f(t)).
fn golden_min(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> (f64, f64) {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let mut a = hi - g * (hi - lo);
    let mut b = lo + g * (hi - lo);
    let (mut fa, mut fb) = (f(a), f(b));
    for _ in 0..60 {
        if fa <= fb {
            hi = b;
            (b, fb) = (a, fa);
            a = hi - g * (hi - lo);
            fa = f(a);
        } else {
            lo = a;
            (a, fa) = (b, fb);
            b = lo + g * (hi - lo);
            fb = f(b);
        }
    }
    if fa <= fb { (a, fa) } else { (b, fb) }
}
