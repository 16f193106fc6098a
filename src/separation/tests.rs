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
    f(&Scene::agents_only(agents, controlled, u_law, &goals))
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
    for (row, (w, _)) in f.rows[f.agent_rows..].iter().zip(&f.agent_weights) {
        worst = worst.max((row.b - row.lhs(u)) / w);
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
fn where_the_law_gates_its_formation_term_off_the_agent_is_pulled_to_its_spot() {
    // Two agents 0.35 m apart, inside each other's d_r: the law gives them (almost) nothing.
    // Agent 0, at rest, has its spot 2 m along -y; agent 1, drifting along +y at 0.3 m/s,
    // 3 m along +y. Neither has the other in its way (no tie-breaker).
    let agents = [
        state([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]),
        state([0.35, 0.0, 1.0], [0.0, 0.3, 0.0]),
    ];
    let goals = [Vector3::new(0.0, -2.0, 1.0), Vector3::new(0.35, 3.0, 1.0)];
    let u_law = [Vector3::zeros(); 2];
    let run = |gamma: &[f64]| {
        let scene = Scene {
            agents: &agents,
            controlled: &[true, true],
            obstacles: &[],
            u_law: &u_law,
            goals: &goals,
            goal_v: &[],
            gamma,
            fence: None,
            spreads: &[],
        };
        let mut out = Outcome::default();
        Filter::new(config(FilterMode::Centralised)).apply(&scene, &mut out);
        out
    };
    // Gamma 0: the whole pull, DEAD_ZONE_PULL towards the spot (as from DEAD_ZONE_REACH
    // away), and agent 1's velocity damped.
    let out = run(&[0.0, 0.0]);
    assert_eq!(out.status, FilterStatus::Kept, "{out:?}");
    let pull = DEAD_ZONE_PULL * DEAD_ZONE_REACH;
    assert_eq!(out.u[0], Vector3::new(0.0, -pull, 0.0), "{out:?}");
    assert!(
        (out.u[1].y - (pull - DEAD_ZONE_DAMPING * 0.3)).abs() < 1e-12,
        "{out:?}"
    );
    assert_eq!((out.u[1].x, out.u[1].z), (0.0, 0.0), "{out:?}");
    // Half gated off: half of it. Gamma 1 (nothing gated): none of it.
    let half = run(&[0.5, 0.5]);
    assert!((half.u[0].y - 0.5 * out.u[0].y).abs() < 1e-9, "{half:?}");
    let none = run(&[1.0, 1.0]);
    assert_eq!(none.u[0], u_law[0]);
    assert_eq!(none.u[1], u_law[1]);
}

#[test]
fn a_crowded_pair_spends_its_margin_more_slowly() {
    use barrier::{CROWD_FREE, KAPPA, crowd_kappa};
    let free = CROWD_FREE as usize;
    assert_eq!(crowd_kappa(1, 1), KAPPA);
    assert_eq!(crowd_kappa(free, free), KAPPA);
    assert_eq!(crowd_kappa(2 * free, 2 * free), KAPPA / 2.0);
    assert_eq!(crowd_kappa(0, 4 * free), KAPPA / 2.0);
    // In the filter: the same pair, 1 m apart and closing at 1 m/s, alone and with five
    // bystanders 0.5 m behind and beside each of its agents, asks for more braking in the
    // crowd.
    let pair = [
        state([0.0, 0.0, 1.0], [0.5, 0.0, 0.0]),
        state([1.0, 0.0, 1.0], [-0.5, 0.0, 0.0]),
    ];
    let mut crowd = pair.to_vec();
    for deg in [90.0f64, 135.0, 180.0, 225.0, 270.0] {
        let (s, c) = deg.to_radians().sin_cos();
        crowd.push(state([0.5 * c, 0.5 * s, 1.0], [0.0; 3]));
        crowd.push(state([1.0 - 0.5 * c, 0.5 * s, 1.0], [0.0; 3]));
    }
    let rhs = |agents: &[DroneState]| {
        let u_law = vec![Vector3::zeros(); agents.len()];
        let goals = ahead(agents, &u_law);
        let controlled = vec![true; agents.len()];
        let scene = Scene::agents_only(agents, &controlled, &u_law, &goals);
        let mut f = Filter::new(config(FilterMode::Centralised));
        f.predict(&scene);
        f.find_barriers();
        f.barriers
            .iter()
            .find(|(p, _)| *p == [0, 1])
            .expect("the pair's row")
            .1
            .b
    };
    assert!(
        rhs(&crowd) > rhs(&pair) + 0.5,
        "{} vs {}",
        rhs(&crowd),
        rhs(&pair)
    );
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
        // The hardest braking there is (the row asks exactly the box; the soft row's penalty
        // leaves it about reach / (2 rho w^2) short).
        assert!(
            (out.u[0].x + COMMAND_BOX.x).abs() < 1e-5 && (out.u[1].x - COMMAND_BOX.x).abs() < 1e-5,
            "{out:?}"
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
            &Scene::agents_only(&states, &controlled, &u_law, goals),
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
        gamma in prop::collection::vec(prop_oneof![-1.0f64..2.0, Just(f64::NAN), Just(f64::NEG_INFINITY)], 9),
        spot_speed in -2.0f64..2.0,
    ) {
        let mode = if decentralised { FilterMode::Decentralised } else { FilterMode::Centralised };
        let mut f = Filter::new(Separation { z_scale, ..config(mode) });
        let goals = ahead(&agents, &u_law);
        let goal_v = vec![Vector3::new(spot_speed, -spot_speed, 0.0); agents.len()];
        let fence = fenced.then_some((Vector3::new(-2.0, -2.0, 0.2), Vector3::new(2.0, 2.0, 2.0)));
        let scene = Scene { agents: &agents, controlled: &controlled, obstacles: &obstacles, u_law: &u_law, goals: &goals, goal_v: &goal_v, gamma: &gamma[..agents.len()], fence, spreads: &[] };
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
        if out.slack > 1e-6 && out.status == FilterStatus::Kept {
            // Slack is only used when the box cannot satisfy a row as its barrier asks: a
            // command kept as it is then lies outside the box (it meets the row's cap there;
            // the output stage's limits clip it).
            let outside = out.u.iter().enumerate().any(|(i, u)| {
                controlled[i] && (0..3).any(|a| u[a].abs() > COMMAND_BOX[a])
            });
            prop_assert!(outside, "kept with slack {} inside the box: {:?}", out.slack, out.u);
        }
    }

    #[test]
    fn with_nothing_in_range_the_command_is_the_laws_to_the_bit(
        (agents, controlled, _obstacles, u_law) in scene_strategy(),
        decentralised in any::<bool>(),
        gamma in prop::collection::vec(0.0f64..=1.0, 9),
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
        // Gamma as the law might give it (it sees farther than the filter's rows reach).
        let gamma = &gamma[..spread.len()];
        let scene = Scene { agents: &spread, controlled: &controlled, obstacles: &[], u_law: &u_law, goals: &goals, goal_v: &[], gamma, fence: None, spreads: &[] };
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
        goal_v: &[],
        gamma: &[],
        fence,
        spreads: &[],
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

#[test]
fn a_command_that_is_not_finite_is_never_sent() {
    // A lone agent (no row), and one of a close pair; each with a NaN law command, moving.
    let lone = [state([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])];
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    let pair = [
        state([5.0, 0.0, 1.0], [0.0; 3]),
        state([5.3, 0.0, 1.0], [-0.5, 0.0, 0.0]),
        state([-5.0, 0.0, 1.0], [0.0, 1.0, 0.0]),
    ];
    for mode in [FilterMode::Centralised, FilterMode::Decentralised] {
        let mut f = Filter::new(config(mode));
        let mut out = Outcome::default();
        with_scene(&lone, &[true], &[nan], |scene| f.apply(scene, &mut out));
        assert_eq!(out.status, FilterStatus::Braking, "{mode:?}");
        // Stopping: against its velocity, at most the braking acceleration.
        assert!(out.u[0].x < 0.0 && out.u[0].norm() <= f.config().max_acceleration);
        let u_law = [Vector3::zeros(), Vector3::zeros(), nan];
        with_scene(&pair, &[true; 3], &u_law, |scene| f.apply(scene, &mut out));
        assert_eq!(out.status, FilterStatus::Braking, "{mode:?}");
        assert!(
            out.u.iter().all(|u| u.iter().all(|c| c.is_finite())),
            "{:?}",
            out.u
        );
        assert!(out.u[2].y < 0.0, "the lone agent stops: {:?}", out.u[2]);
    }
}
