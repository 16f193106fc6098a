use nalgebra::Vector3;
use proptest::prelude::*;

use super::*;

fn state(p: [f64; 3], v: [f64; 3]) -> DroneState {
    DroneState {
        p: Vector3::from(p),
        v: Vector3::from(v),
    }
}

/// Goals a metre ahead along each law command.
fn ahead(agents: &[DroneState], u: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    agents
        .iter()
        .zip(u)
        .map(|(s, u)| s.p + u.try_normalize(1e-12).unwrap_or_default())
        .collect()
}

/// Runs `f` on the scene of `agents` (`controlled` among them, no obstacle) with the law's
/// commands `u_law`, each agent's spot a metre ahead along its command.
fn with_scene<R>(
    agents: &[DroneState],
    controlled: &[bool],
    u_law: &[Vector3<f64>],
    f: impl FnOnce(&Scene<'_>) -> R,
) -> R {
    let goals = ahead(agents, u_law);
    f(&Scene {
        agents,
        controlled,
        obstacles: &[],
        u_law,
        goals: &goals,
        fence: None,
    })
}

fn config(mode: FilterMode) -> Separation {
    Separation {
        mode,
        ..Separation::default()
    }
}

/// The violation of every pair barrier by `u` (the full, unshared rows), and of the agents'
/// own rows of the last apply.
fn worst_violation(f: &mut Filter, scene: &Scene<'_>, u: &[Vector3<f64>]) -> f64 {
    f.predict(scene);
    f.find_barriers();
    let mut worst: f64 = 0.0;
    for ([a, b], bar) in &f.barriers {
        let ua = f.objects[*a].var.map_or(Vector3::zeros(), |i| u[i]);
        let ub = f.objects[*b].var.map_or(Vector3::zeros(), |j| u[j]);
        worst = worst.max(bar.b - bar.c.dot(&(ua - ub)));
    }
    // The agents' own rows (fence, floor, speed) of the last apply.
    for row in &f.rows[f.agent_rows..] {
        worst = worst.max(row.b - row.lhs(u));
    }
    worst
}

#[test]
fn off_and_clear_are_the_law_to_the_bit() {
    let agents = [
        state([0.0, 0.0, 1.0], [0.1, 0.0, 0.0]),
        state([3.0, 0.0, 1.0], [0.0; 3]),
    ];
    let u_law = [Vector3::new(0.3, -0.2, 0.1), Vector3::new(1e-17, 2.5, -0.7)];
    with_scene(&agents, &[true, true], &u_law, |scene| {
        for mode in [
            FilterMode::Off,
            FilterMode::Centralised,
            FilterMode::Decentralised,
        ] {
            let mut out = Outcome::default();
            Filter::new(config(mode)).apply(scene, &mut out);
            assert_eq!(out.u, u_law);
            assert!(!out.changed());
            let expect = if mode == FilterMode::Off {
                FilterStatus::Off
            } else {
                FilterStatus::Clear
            };
            assert_eq!(out.status, expect);
        }
    });
}

#[test]
fn a_head_on_pair_is_slowed_and_nudged_to_its_right() {
    let agents = [
        state([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
        state([0.6, 0.0, 1.0], [-1.0, 0.0, 0.0]),
    ];
    let u_law = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(-1.0, 0.0, 0.0)];
    with_scene(&agents, &[true, true], &u_law, |scene| {
        for mode in [FilterMode::Centralised, FilterMode::Decentralised] {
            let mut f = Filter::new(config(mode));
            let mut out = Outcome::default();
            f.apply(scene, &mut out);
            assert_eq!(out.status, FilterStatus::Solved, "{mode:?}");
            assert!(
                out.u[0].x < 0.0 && out.u[1].x > 0.0,
                "{mode:?}: {:?}",
                out.u
            );
            assert!(
                out.u[0].y < 0.0 && out.u[1].y > 0.0,
                "{mode:?}: {:?}",
                out.u
            );
            assert_eq!(out.active, vec![[0, 1]]);
            assert!(worst_violation(&mut f, scene, &out.u) <= out.slack + 1e-6);
        }
    });
}

#[test]
fn an_obstacle_takes_no_share_and_a_landing_drone_is_an_obstacle() {
    let agents = [
        state([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
        state([0.6, 0.0, 1.0], [0.0; 3]),
    ];
    let u_law = [Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.5, 0.0, 0.0)];
    with_scene(&agents, &[true, false], &u_law, |scene| {
        let mut f = Filter::new(config(FilterMode::Decentralised));
        let mut out = Outcome::default();
        f.apply(scene, &mut out);
        assert_eq!(
            out.u[1], u_law[1],
            "a drone out of the formation is not steered"
        );
        assert!(out.u[0].x < 0.0);
        assert!(worst_violation(&mut f, scene, &out.u) <= out.slack + 1e-6);
    });
}

#[test]
fn an_unreachable_constraint_reports_its_slack_and_holds_the_box() {
    // Already inside the distance and closing fast: no command in the box can satisfy it.
    let agents = [
        state([0.0, 0.0, 1.0], [2.0, 0.0, 0.0]),
        state([0.2, 0.0, 1.0], [-2.0, 0.0, 0.0]),
    ];
    let u_law = [Vector3::zeros(); 2];
    with_scene(&agents, &[true, true], &u_law, |scene| {
        let mut out = Outcome::default();
        // No prediction: the two are 0.2 m apart now, closing at 4 m/s.
        let cfg = Separation {
            latency: 0.0,
            ..config(FilterMode::Centralised)
        };
        Filter::new(cfg).apply(scene, &mut out);
        assert!(out.slack > 1.0, "{out:?}");
        assert_eq!(out.active, vec![[0, 1]]);
        assert!(
            (out.u[0].x + COMMAND_BOX.x).abs() < 1e-9 && (out.u[1].x - COMMAND_BOX.x).abs() < 1e-9
        );
    });
}

#[test]
fn the_speed_limit_holds_back_a_fast_agent() {
    let agents = [state([0.0, 0.0, 1.0], [1.6, 0.0, 0.0])];
    let u_law = [Vector3::new(2.0, 0.0, 0.0)];
    with_scene(&agents, &[true], &u_law, |scene| {
        let mut out = Outcome::default();
        Filter::new(config(FilterMode::Centralised)).apply(scene, &mut out);
        assert_eq!(out.status, FilterStatus::Solved);
        assert!(out.u[0].x < 0.0, "{:?}", out.u[0]);
    });
}

/// Double integrators driven by a PD law to their goals, through the filter.
fn fly(
    starts: &[Vector3<f64>],
    goals: &[Vector3<f64>],
    mode: FilterMode,
    seconds: f64,
) -> (f64, f64) {
    let dt = 0.01;
    let mut f = Filter::new(config(mode));
    let mut states: Vec<DroneState> = starts
        .iter()
        .map(|p| DroneState {
            p: *p,
            v: Vector3::zeros(),
        })
        .collect();
    let controlled = vec![true; starts.len()];
    let mut out = Outcome::default();
    let mut closest = f64::INFINITY;
    for _ in 0..(seconds / dt) as usize {
        let u_law: Vec<Vector3<f64>> = states
            .iter()
            .zip(goals)
            .map(|(s, g)| (g - s.p) * 2.0 - s.v * 3.0)
            .collect();
        f.apply(
            &Scene {
                agents: &states,
                controlled: &controlled,
                obstacles: &[],
                u_law: &u_law,
                goals,
                fence: None,
            },
            &mut out,
        );
        for (s, u) in states.iter_mut().zip(&out.u) {
            s.p += s.v * dt + u * (0.5 * dt * dt);
            s.v += u * dt;
        }
        for a in 0..states.len() {
            for b in a + 1..states.len() {
                closest = closest.min((states[a].p - states[b].p).norm());
            }
        }
    }
    let worst_goal = states
        .iter()
        .zip(goals)
        .map(|(s, g)| (s.p - g).norm())
        .fold(0.0, f64::max);
    (closest, worst_goal)
}

#[test]
fn symmetric_swaps_do_not_deadlock() {
    let d = Separation::default().min_distance;
    for mode in [FilterMode::Centralised, FilterMode::Decentralised] {
        for (n, radius) in [(2, 1.0), (4, 1.0), (8, 1.5)] {
            let (starts, goals) = crate::bench::antipodal_circle(n, radius);
            let (closest, worst) = fly(&starts, &goals, mode, 30.0);
            assert!(closest >= d - 0.02, "{mode:?} {n}: closest {closest}");
            assert!(
                worst < 0.05,
                "{mode:?} {n}: an agent is {worst} m from its spot"
            );
        }
    }
}

fn scene_strategy() -> impl Strategy<
    Value = (
        Vec<DroneState>,
        Vec<bool>,
        Vec<DroneState>,
        Vec<Vector3<f64>>,
    ),
> {
    let v3 = |r: f64| (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| Vector3::new(x, y, z));
    let body = move |r: f64, s: f64| (v3(r), v3(s)).prop_map(|(p, v)| DroneState { p, v });
    (2usize..9, 0usize..3).prop_flat_map(move |(n, m)| {
        (
            prop::collection::vec(body(1.5, 2.0), n),
            prop::collection::vec(prop::bool::weighted(0.85), n),
            prop::collection::vec(body(1.5, 0.5), m),
            prop::collection::vec(v3(6.0), n),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn the_filtered_command_satisfies_every_row_or_reports_its_slack(
        (agents, controlled, obstacles, u_law) in scene_strategy(),
        decentralised in any::<bool>(),
        z_scale in 0.5f64..3.0,
        fenced in any::<bool>(),
    ) {
        let mode = if decentralised { FilterMode::Decentralised } else { FilterMode::Centralised };
        let mut f = Filter::new(Separation { z_scale, ..config(mode) });
        let goals = ahead(&agents, &u_law);
        let fence = fenced.then_some((Vector3::new(-2.0, -2.0, 0.2), Vector3::new(2.0, 2.0, 2.0)));
        let scene = Scene { agents: &agents, controlled: &controlled, obstacles: &obstacles, u_law: &u_law, goals: &goals, fence };
        let mut out = Outcome::default();
        f.apply(&scene, &mut out);
        prop_assert!(out.u.iter().all(|u| u.iter().all(|c| c.is_finite())));
        prop_assert!(out.slack.is_finite() && out.slack >= 0.0);
        for (i, u) in out.u.iter().enumerate() {
            if !controlled[i] {
                prop_assert_eq!(*u, u_law[i]);
            } else if matches!(out.status, FilterStatus::Solved | FilterStatus::SweepLimit) && f.boxed[i] {
                prop_assert!((0..3).all(|a| u[a].abs() <= COMMAND_BOX[a]));
            }
        }
        let worst = worst_violation(&mut f, &scene, &out.u);
        prop_assert!(worst <= out.slack + 1e-6, "violation {} slack {}", worst, out.slack);
        if out.slack > 1e-6 {
            // Slack is only used when the box cannot satisfy a row.
            prop_assert!(out.status != FilterStatus::Kept);
        }
    }

    #[test]
    fn with_nothing_in_range_the_command_is_the_laws_to_the_bit(
        (agents, controlled, _obstacles, u_law) in scene_strategy(),
        decentralised in any::<bool>(),
    ) {
        // The same agents spread 4 m apart, 2 m up and slow: no pair can come near within a
        // tick, nor the floor.
        let spread: Vec<DroneState> = agents
            .iter()
            .enumerate()
            .map(|(i, s)| DroneState { p: s.p * 0.1 + Vector3::new(4.0 * i as f64, 0.0, 2.0), v: s.v * 0.1 })
            .collect();
        let mode = if decentralised { FilterMode::Decentralised } else { FilterMode::Centralised };
        let goals = ahead(&spread, &u_law);
        let scene = Scene { agents: &spread, controlled: &controlled, obstacles: &[], u_law: &u_law, goals: &goals, fence: None };
        let mut out = Outcome::default();
        Filter::new(config(mode)).apply(&scene, &mut out);
        prop_assert_eq!(out.status, FilterStatus::Clear);
        for (a, b) in out.u.iter().zip(&u_law) {
            prop_assert!(a.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }
}

/// The command for one agent alone in the scene, with `fence`.
fn alone(
    agent: DroneState,
    u_law: Vector3<f64>,
    goal: Vector3<f64>,
    fence: Option<(Vector3<f64>, Vector3<f64>)>,
    mode: FilterMode,
) -> Outcome {
    let scene = Scene {
        agents: &[agent],
        controlled: &[true],
        obstacles: &[],
        u_law: &[u_law],
        goals: &[goal],
        fence,
    };
    let mut out = Outcome::default();
    Filter::new(config(mode)).apply(&scene, &mut out);
    out
}

#[test]
fn the_floor_and_the_fence_hold_an_agent_in() {
    // Falling towards the floor at 2 m/s from 0.4 m, the law pushing down: the filter brakes.
    let falling = state([0.0, 0.0, 0.4], [0.0, 0.0, -2.0]);
    let down = Vector3::new(0.0, 0.0, -1.0);
    for fence in [None, Some((Vector3::repeat(-3.0), Vector3::repeat(3.0)))] {
        let out = alone(
            falling,
            down,
            Vector3::new(0.0, 0.0, 1.0),
            fence,
            FilterMode::Centralised,
        );
        assert_eq!(out.status, FilterStatus::Solved);
        assert!(out.u[0].z > 1.0, "{:?}", out.u[0]);
    }
    // Flying at the east wall of a 2 m fence at 1.2 m/s: held back; without a fence, free.
    let east = state([1.6, 0.0, 1.0], [1.2, 0.0, 0.0]);
    let on = Vector3::new(0.5, 0.0, 0.0);
    let run = |fence| {
        alone(
            east,
            on,
            Vector3::new(3.0, 0.0, 1.0),
            fence,
            FilterMode::Decentralised,
        )
        .u[0]
    };
    assert!(run(Some((Vector3::repeat(-2.0), Vector3::repeat(2.0)))).x < -1.0);
    assert_eq!(run(None), on);
}
