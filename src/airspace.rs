//! What a mission asks of the room and of the radio packets, checked before anything flies
//! (two of `cfbridge check`'s conditions). Pure.
//!
//! - The geofence: every flown drone's start and take-off point inside it, and every agent's
//!   formation spot r(t) + f_p,i(t) over the law phase at least `min_distance / 2` inside it
//!   when the separation filter is on (the filter keeps every centre that far from each face,
//!   so a spot closer to a wall cannot be reached), inside it when the filter is off.
//! - The packets: the full-state setpoint carries positions as signed 16-bit millimetres
//!   (crazyflie-lib's `setpoint_full_state`, the firmware's `fullStatePacket_t`), so every
//!   start and spot must lie within +-32.767 m on each axis.

use nalgebra::Vector3;

use crate::law::Shape;
use crate::mission::Mission;
use crate::mission::SPOT_STEP;
use crate::separation::FilterMode;
use crate::theorem::Condition;

/// Name of the geofence condition in `check`'s table and JSON.
pub const GEOFENCE_CONDITION: &str = "geofence: starts, take-off and spots inside";
/// Name of the packet-range condition.
pub const PACKET_CONDITION: &str = "packets: positions within +-32.767 m";

/// Largest position a full-state setpoint carries, m (i16 millimetres).
pub const PACKET_RANGE_M: f64 = i16::MAX as f64 / 1000.0;

/// Most time samples of the spots taken.
const MAX_SAMPLES: usize = 20_000;

/// A point the mission asks a drone to be at: what it is, and where.
#[derive(Debug, Clone, PartialEq)]
struct Point {
    what: String,
    p: Vector3<f64>,
    /// A formation spot (held off the floor and `min_distance / 2` inside with the filter
    /// on), not a start or a take-off point.
    spot: bool,
}

/// The law-phase times at which the spots are looked at, and how far a spot may stray from
/// the nearest of them, m. Every leg's start and end are among them: r(t) is linear between,
/// so with a constant shape (the box is convex) they are exact. A rotating or scaling shape is
/// sampled besides at most 0.5 degrees of turn or 1/720 of a period apart (every
/// [`SPOT_STEP`] s at most); when the samples are capped, half the largest step a spot takes
/// between two samples is the stray.
fn spot_times(mission: &Mission) -> (Vec<f64>, f64) {
    let law = &mission.law;
    let duration = law.reference().duration().max(0.0);
    let mut times: Vec<f64> = std::iter::once(0.0)
        .chain(law.reference().legs().flat_map(|(t0, t1, _)| [t0, t1]))
        .filter(|t| t.is_finite())
        .collect();
    let dt = match *law.shape() {
        Shape::Rotating { rate_deg_s, .. } if rate_deg_s != 0.0 => {
            SPOT_STEP.min(0.5 / rate_deg_s.abs())
        }
        Shape::Scaling {
            amplitude,
            period_s,
        } if amplitude != 0.0 => SPOT_STEP.min(period_s / 720.0),
        _ => f64::INFINITY,
    };
    let mut stray = 0.0;
    if dt.is_finite() && dt > 0.0 && duration > 0.0 {
        let k = ((duration / dt).ceil() as usize).clamp(1, MAX_SAMPLES);
        let uniform: Vec<f64> = (0..=k).map(|s| duration * s as f64 / k as f64).collect();
        if (duration / dt).ceil() as usize > MAX_SAMPLES {
            for w in uniform.windows(2) {
                for i in 0..law.drones() {
                    stray = f64::max(stray, (law.spot(i, w[1]) - law.spot(i, w[0])).norm() / 2.0);
                }
            }
        }
        times.extend(uniform);
    }
    times.sort_by(f64::total_cmp);
    times.dedup();
    (times, stray)
}

/// Every point the mission puts a drone at: flown starts, take-off points, and each agent's
/// spot at [`spot_times`]; and the spots' stray.
fn points(mission: &Mission) -> (Vec<Point>, f64) {
    let mut out = Vec::new();
    for cf in mission.crazyflies().iter().filter(|c| c.flown) {
        let p = cf.initial_position;
        out.push(Point {
            what: format!("{}'s start", cf.name),
            p,
            spot: false,
        });
        out.push(Point {
            what: format!("{}'s take-off point", cf.name),
            p: p + Vector3::new(0.0, 0.0, mission.takeoff.height),
            spot: false,
        });
    }
    let (times, stray) = spot_times(mission);
    for &t in &times {
        for (i, d) in mission.drones.iter().enumerate() {
            out.push(Point {
                what: format!("{}'s spot at t = {t:.2} s", d.name),
                p: mission.law.spot(i, t),
                spot: true,
            });
        }
    }
    (out, stray)
}

/// How far inside the box `(lo, hi)` shrunk by `margin` the point `p` is, m (negative:
/// outside; NaN counts as far outside).
fn inside(p: &Vector3<f64>, lo: &Vector3<f64>, hi: &Vector3<f64>, margin: f64) -> f64 {
    (0..3)
        .map(|a| (p[a] - lo[a] - margin).min(hi[a] - margin - p[a]))
        .fold(f64::INFINITY, |m, x| {
            if x.is_nan() {
                f64::NEG_INFINITY
            } else {
                m.min(x)
            }
        })
}

/// `mission`'s geofence condition and its packet-range condition (in that order), from one
/// look at its points.
pub fn conditions(mission: &Mission) -> [Condition; 2] {
    let (points, stray) = points(mission);
    [geofence_of(mission, &points, stray), packet_of(&points)]
}

/// The geofence condition of `mission`: starts and take-off points inside the geofence;
/// spots inside it and above the floor (z = 0, which holds with no geofence too), with the
/// filter on `min_distance / 2` inside each face and above the floor (it holds every centre
/// so), and by the sampling's stray more.
fn geofence_of(mission: &Mission, points: &[Point], stray: f64) -> Condition {
    let name = GEOFENCE_CONDITION.to_string();
    let inf = Vector3::repeat(f64::INFINITY);
    let (lo, hi) = mission.safety.geofence.unwrap_or((-inf, inf));
    let floor = Vector3::new(lo.x, lo.y, lo.z.max(0.0));
    let filter = if mission.separation.mode != FilterMode::Off {
        mission.separation.min_distance / 2.0
    } else {
        0.0
    };
    let worst = points
        .iter()
        .map(|q| {
            let m = if q.spot {
                inside(&q.p, &floor, &hi, filter + stray)
            } else {
                inside(&q.p, &lo, &hi, 0.0)
            };
            (m, q)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let fence = if mission.safety.geofence.is_some() {
        "the geofence"
    } else {
        "the room (no geofence: the floor only)"
    };
    let Some((margin, q)) = worst.filter(|w| w.0.is_finite() || w.0 < 0.0) else {
        return Condition {
            name,
            holds: true,
            margin: f64::MAX,
            detail: format!("nothing can leave {fence}"),
        };
    };
    let at = format!("({:.2}, {:.2}, {:.2})", q.p.x, q.p.y, q.p.z);
    let why = match (filter > 0.0, stray > 0.0) {
        (true, true) => "min_distance / 2 and the sampling's stray",
        (true, false) => "min_distance / 2",
        (false, _) => "the sampling's stray",
    };
    let need = if q.spot && filter + stray > 0.0 {
        format!(
            " (spots {:.3} m inside each face and above the floor: {why})",
            filter + stray
        )
    } else {
        String::new()
    };
    let detail = if margin > 0.0 {
        format!(
            "closest to a face: {} at {at}, {margin:.3} m inside{need}",
            q.what
        )
    } else {
        format!("{} at {at} is outside {fence}{need}", q.what)
    };
    Condition {
        name,
        holds: margin > 0.0,
        margin,
        detail,
    }
}

/// The packet-range condition of these points.
fn packet_of(points: &[Point]) -> Condition {
    let worst = points
        .iter()
        .map(|q| {
            let m =
                q.p.iter()
                    .map(|x| PACKET_RANGE_M - x.abs())
                    .fold(f64::INFINITY, |m, x| {
                        if x.is_nan() {
                            f64::NEG_INFINITY
                        } else {
                            m.min(x)
                        }
                    });
            (m, q)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let (margin, detail) = match worst {
        None => (f64::MAX, "nothing flies".to_string()),
        Some((m, q)) => {
            let at = format!("({:.3}, {:.3}, {:.3})", q.p.x, q.p.y, q.p.z);
            let detail = if m >= 0.0 {
                format!("farthest: {} at {at}", q.what)
            } else {
                format!(
                    "{} at {at} is beyond what a full-state setpoint carries (+-{PACKET_RANGE_M} m, 16-bit millimetres)",
                    q.what
                )
            };
            (m, detail)
        }
    };
    Condition {
        name: PACKET_CONDITION.to_string(),
        holds: margin >= 0.0,
        margin,
        detail,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: &str = include_str!("../config/paper.toml");

    fn mission(text: &str) -> Mission {
        Mission::parse(text, "paper.toml").unwrap()
    }

    fn geofence_condition(m: &Mission) -> Condition {
        conditions(m)[0].clone()
    }

    fn packet_condition(m: &Mission) -> Condition {
        conditions(m)[1].clone()
    }

    #[test]
    fn the_paper_mission_fits_its_room_and_its_packets() {
        let m = mission(PAPER);
        let g = geofence_condition(&m);
        assert!(g.holds, "{g:?}");
        let p = packet_condition(&m);
        assert!(p.holds, "{p:?}");
    }

    #[test]
    fn a_take_off_through_the_ceiling_fails_and_names_the_drone() {
        let m = mission(&PAPER.replace("height = 1.0", "height = 5.0"));
        let g = geofence_condition(&m);
        assert!(!g.holds, "{g:?}");
        assert!(g.detail.contains("take-off point"), "{}", g.detail);
    }

    #[test]
    fn a_spot_at_the_wall_fails_with_the_filter_on_but_not_off() {
        // The room ends just beyond the line leg's end: spots come within min_distance / 2.
        let text = PAPER.replace(
            "geofence_max = [3.5, 2.5, 2.5]",
            "geofence_max = [3.5, 2.5, 1.05]",
        );
        let g = geofence_condition(&mission(&text));
        assert!(!g.holds, "{g:?}");
        assert!(g.detail.contains("spot"), "{}", g.detail);
        let off = geofence_condition(&mission(
            &text.replace("mode = \"centralised\"", "mode = \"off\""),
        ));
        assert!(off.holds, "{off:?}");
    }

    #[test]
    fn a_start_beyond_the_packet_range_fails() {
        let text = PAPER
            .replace(
                "geofence_min = [-3.5, -2.5, -0.1]",
                "geofence_min = [-50.0, -2.5, -0.1]",
            )
            .replace(
                "geofence_max = [3.5, 2.5, 2.5]",
                "geofence_max = [50.0, 2.5, 2.5]",
            );
        assert!(packet_condition(&mission(&text)).holds);
        let moved = text.replace(
            "initial_position = [-2.0, -0.4, 0.0]",
            "initial_position = [-40.0, -0.4, 0.0]",
        );
        let p = packet_condition(&mission(&moved));
        assert!(!p.holds, "{p:?}");
        assert!(p.margin < 0.0);
    }

    #[test]
    fn a_fast_rotating_or_scaling_formation_is_seen_between_its_turns() {
        // The paper's spots are 0.45 m off the line (y), 0.6 m from the centre: a room 1.16 m
        // wide holds them only when they do not turn or grow; 7200 deg/s is a full turn
        // every 0.05 s, a scaling of period 0.1 s is back to 1 at every 0.05 s sample.
        let narrow = PAPER
            .replace(
                "geofence_min = [-3.5, -2.5, -0.1]",
                "geofence_min = [-3.5, -0.58, -0.1]",
            )
            .replace(
                "geofence_max = [3.5, 2.5, 2.5]",
                "geofence_max = [3.5, 0.58, 2.5]",
            )
            .replace("mode = \"centralised\"", "mode = \"off\"");
        let still = geofence_condition(&mission(&narrow));
        assert!(still.holds, "{still:?}");
        for shape in [
            "shape = \"rotating\"\nrate_deg_s = 7200.0\naxis = [0.0, 0.0, 1.0]",
            "shape = \"scaling\"\namplitude = 0.9\nperiod_s = 0.1",
        ] {
            let m = mission(&narrow.replace("shape = \"constant\"", shape));
            let g = geofence_condition(&m);
            assert!(!g.holds, "{shape}: {g:?}");
        }
    }

    #[test]
    fn spots_on_the_floor_fail_with_the_filter_on_even_without_a_geofence() {
        let text: String = PAPER
            .lines()
            .filter(|l| !l.starts_with("geofence_"))
            .collect::<Vec<_>>()
            .join("\n");
        let low = text.replace("start = [-1.5, 0.0, 1.0]", "start = [-1.5, 0.0, 0.1]");
        let low = low.replace("to = [1.5, 0.0, 1.0]", "to = [1.5, 0.0, 0.1]");
        let g = geofence_condition(&mission(&low));
        assert!(!g.holds, "{g:?}");
        assert!(g.detail.contains("floor"), "{}", g.detail);
        let under = text.replace("start = [-1.5, 0.0, 1.0]", "start = [-1.5, 0.0, -1.0]");
        let off = under.replace("mode = \"centralised\"", "mode = \"off\"");
        assert!(!geofence_condition(&mission(&off)).holds, "under the floor");
    }

    #[test]
    fn no_geofence_holds() {
        let text: String = PAPER
            .lines()
            .filter(|l| !l.starts_with("geofence_"))
            .collect::<Vec<_>>()
            .join("\n");
        assert!(geofence_condition(&mission(&text)).holds);
    }
}
