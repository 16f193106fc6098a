//! The paper's mission with the law in isolation: every drone a point mass (the paper's double
//! integrator), the law at 100 Hz from the end of take-off. The agents must cross without
//! colliding, reach their spots before the line leg, and pass the obstacle.

use cfbridge::law::{Command, DroneState, Snapshot, Workspace};
use cfbridge::mission::Mission;
use cfbridge::separation::{FilterMode, Separation, Stage};
use cfbridge_sim::physics::point_mass::PointMass;
use nalgebra::Vector3;

struct Run {
    min_pair: f64,
    min_obstacle: f64,
    worst_error_at_14s: f64,
    final_error: f64,
}

fn fly(mission: &Mission) -> Run {
    fly_with(
        mission,
        Separation {
            mode: FilterMode::Off,
            ..mission.separation
        },
    )
}

fn fly_with(mission: &Mission, separation: Separation) -> Run {
    let law = &mission.law;
    let h = mission.takeoff.height;
    let mut bodies: Vec<PointMass> = mission
        .drones
        .iter()
        .map(|d| PointMass::at_rest(d.initial_position + Vector3::new(0.0, 0.0, h)))
        .collect();
    let obstacles: Vec<Vector3<f64>> = mission
        .obstacles
        .iter()
        .map(|o| o.initial_position() + Vector3::new(0.0, 0.0, h))
        .collect();
    let dt = 1.0 / mission.rate_hz;
    let ticks = (law.reference().duration() * mission.rate_hz).round() as usize;
    let (mut ws, mut out) = (Workspace::new(), Vec::<Command>::new());
    let mut stage = Stage::new(separation, mission.safety.geofence);
    let still = vec![Vector3::zeros(); obstacles.len()];
    let flying = vec![true; bodies.len()];
    let mut states = Vec::new();
    let mut run = Run {
        min_pair: f64::INFINITY,
        min_obstacle: f64::INFINITY,
        worst_error_at_14s: 0.0,
        final_error: 0.0,
    };
    for k in 0..=ticks {
        let t = k as f64 * dt;
        states.clear();
        states.extend(bodies.iter().map(|b| DroneState { p: b.p, v: b.v }));
        for (i, a) in states.iter().enumerate() {
            for b in &states[i + 1..] {
                run.min_pair = run.min_pair.min((a.p - b.p).norm());
            }
            for o in &obstacles {
                run.min_obstacle = run.min_obstacle.min((a.p - o).norm());
            }
        }
        let error = |i: usize| (states[i].p - law.spot(i, t)).norm();
        let worst = (0..states.len()).map(error).fold(0.0, f64::max);
        if (t - 14.0).abs() < dt / 2.0 {
            run.worst_error_at_14s = worst;
        }
        run.final_error = worst;
        let snap = Snapshot {
            t,
            drones: &states,
            obstacles: &obstacles,
        };
        law.inputs(&snap, &mut ws, &mut out).unwrap();
        let filtered = stage.run(law, t, &states, &flying, &out, &obstacles, &still, &[]);
        for (b, u) in bodies.iter_mut().zip(&filtered.u) {
            b.step(u, dt);
        }
    }
    run
}

#[test]
fn paper_mission_crosses_forms_and_passes_the_obstacle() {
    let m = Mission::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml")).unwrap();
    let r = fly(&m);
    eprintln!(
        "min pair {:.3} m, min obstacle {:.3} m, worst error at 14 s {:.4} m, final {:.4} m",
        r.min_pair, r.min_obstacle, r.worst_error_at_14s, r.final_error
    );
    // With the paper's gains and no limit on u, cf2 and cf4 meet head on at about 0.7 m/s
    // within the first second; the potential (mu = 0.5 m^2/s^2 of "energy") stops them about
    // 6 cm apart. The law keeps them apart; it does not keep a Crazyflie's width between them.
    assert!(r.min_pair > 0.05, "agents came within {:.3} m", r.min_pair);
    assert!(
        r.min_obstacle > 0.2,
        "an agent came within {:.3} m of the obstacle",
        r.min_obstacle
    );
    assert!(
        r.worst_error_at_14s < 0.1,
        "not in formation at 14 s: {:.3} m",
        r.worst_error_at_14s
    );
    assert!(
        r.final_error < 0.1,
        "not in formation at the end: {:.3} m",
        r.final_error
    );
}

#[test]
fn paper_mission_with_the_filter_keeps_min_distance() {
    let m = Mission::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/paper.toml")).unwrap();
    for mode in [FilterMode::Centralised, FilterMode::Decentralised] {
        let r = fly_with(
            &m,
            Separation {
                mode,
                ..m.separation
            },
        );
        eprintln!(
            "{mode:?}: min pair {:.3} m, min obstacle {:.3} m, worst error at 14 s {:.4} m, final {:.4} m",
            r.min_pair, r.min_obstacle, r.worst_error_at_14s, r.final_error
        );
        let d = m.separation.min_distance;
        assert!(
            r.min_pair >= d - 0.02,
            "{mode:?}: agents came within {:.3} m",
            r.min_pair
        );
        assert!(
            r.min_obstacle >= d - 0.02,
            "{mode:?}: obstacle within {:.3} m",
            r.min_obstacle
        );
        assert!(
            r.worst_error_at_14s < 0.1,
            "{mode:?}: not in formation at 14 s: {:.3} m",
            r.worst_error_at_14s
        );
        assert!(
            r.final_error < 0.1,
            "{mode:?}: not in formation at the end: {:.3} m",
            r.final_error
        );
    }
}
