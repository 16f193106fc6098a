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
    /// How far inside each face it must be, m.
    margin: f64,
}

/// Every point the mission puts a drone at: flown starts, take-off points, and each agent's
/// spot at sampled law times.
fn points(mission: &Mission, spot_margin: f64) -> Vec<Point> {
    let mut out = Vec::new();
    for cf in mission.crazyflies().iter().filter(|c| c.flown) {
        let p = cf.initial_position;
        out.push(Point {
            what: format!("{}'s start", cf.name),
            p,
            margin: 0.0,
        });
        out.push(Point {
            what: format!("{}'s take-off point", cf.name),
            p: p + Vector3::new(0.0, 0.0, mission.takeoff.height),
            margin: 0.0,
        });
    }
    let law = &mission.law;
    let duration = law.reference().duration().max(0.0);
    let samples = ((duration / SPOT_STEP).ceil() as usize).clamp(1, MAX_SAMPLES);
    for s in 0..=samples {
        let t = duration * s as f64 / samples as f64;
        for (i, d) in mission.drones.iter().enumerate() {
            out.push(Point {
                what: format!("{}'s spot at t = {t:.2} s", d.name),
                p: law.spot(i, t),
                margin: spot_margin,
            });
        }
    }
    out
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

/// The geofence condition of `mission`.
pub fn geofence_condition(mission: &Mission) -> Condition {
    let name = GEOFENCE_CONDITION.to_string();
    let Some((lo, hi)) = mission.safety.geofence else {
        return Condition {
            name,
            holds: true,
            margin: f64::MAX,
            detail: "no geofence in [safety]".into(),
        };
    };
    let filter_on = mission.separation.mode != FilterMode::Off;
    let spot_margin = if filter_on {
        mission.separation.min_distance / 2.0
    } else {
        0.0
    };
    let worst = points(mission, spot_margin)
        .into_iter()
        .map(|q| (inside(&q.p, &lo, &hi, q.margin), q))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let Some((margin, q)) = worst else {
        return Condition {
            name,
            holds: true,
            margin: f64::MAX,
            detail: "nothing flies".into(),
        };
    };
    let at = format!("({:.2}, {:.2}, {:.2})", q.p.x, q.p.y, q.p.z);
    let need = if q.margin > 0.0 {
        format!(
            " (spots {:.3} m inside each face: min_distance / 2)",
            q.margin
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
        format!("{} at {at} is outside the geofence{need}", q.what)
    };
    Condition {
        name,
        holds: margin > 0.0,
        margin,
        detail,
    }
}

/// The packet-range condition of `mission`.
pub fn packet_condition(mission: &Mission) -> Condition {
    let worst = points(mission, 0.0)
        .into_iter()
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
    fn no_geofence_holds() {
        let text: String = PAPER
            .lines()
            .filter(|l| !l.starts_with("geofence_"))
            .collect::<Vec<_>>()
            .join("\n");
        assert!(geofence_condition(&mission(&text)).holds);
    }
}
