//! Tests of the whole law: grid against direct sum, the collision term's direction, Gamma.

use nalgebra::Vector3;
use proptest::prelude::*;

use super::shape::ShapeState;
use super::*;

fn hold_at(p: [f64; 3]) -> Reference {
    Reference::new(
        p,
        &[LegSpec {
            to: None,
            until: 10.0,
        }],
    )
    .unwrap()
}

fn law(n: usize, obstacles: usize, offsets: Vec<Vector3<f64>>, shape: Shape) -> FormationLaw {
    let mut knows = vec![false; n];
    knows[0] = true;
    FormationLaw::new(LawSpec {
        graph: Graph::complete(n, 1.0).unwrap(),
        knows_reference: knows,
        offsets,
        shape,
        reference: hold_at([0.0, 0.0, 1.0]),
        zones: ZoneTable::uniform(n, Zones::PAPER).unwrap(),
        gains: Gains::PAPER,
        obstacles,
    })
    .unwrap()
}

fn run(
    law: &FormationLaw,
    drones: &[DroneState],
    obstacles: &[Vector3<f64>],
    t: f64,
) -> Vec<Command> {
    let mut out = Vec::new();
    law.inputs(
        &Snapshot {
            t,
            drones,
            obstacles,
        },
        &mut Workspace::new(),
        &mut out,
    )
    .unwrap();
    out
}

fn at(p: [f64; 3]) -> DroneState {
    DroneState {
        p: Vector3::from(p),
        v: Vector3::zeros(),
    }
}

#[test]
fn u_c_points_away_from_a_neighbour_inside_d_r() {
    let l = law(2, 0, vec![Vector3::zeros(); 2], Shape::Constant);
    let out = run(&l, &[at([0.0, 0.0, 1.0]), at([0.3, 0.1, 1.0])], &[], 0.0);
    let away = Vector3::new(-0.3, -0.1, 0.0).normalize();
    assert!(out[0].u_c.dot(&away) > 0.0, "{:?}", out[0].u_c);
    assert!((out[0].u_c.normalize() - away).norm() < 1e-12);
    // Symmetric: the other drone is pushed the other way by the same amount.
    assert!((out[0].u_c + out[1].u_c).norm() < 1e-12);
    assert_eq!(out[0].gamma, 0.0);
    assert_eq!(out[0].u_f, Vector3::zeros());
}

#[test]
fn gamma_is_one_with_nothing_inside_d_c_and_zero_inside_d_r() {
    let l = law(3, 1, vec![Vector3::zeros(); 3], Shape::Constant);
    let far = [
        at([0.0, 0.0, 1.0]),
        at([5.0, 0.0, 1.0]),
        at([0.0, 5.0, 1.0]),
    ];
    let out = run(&l, &far, &[Vector3::new(-5.0, 0.0, 1.0)], 0.0);
    assert!(
        out.iter()
            .all(|c| c.gamma == 1.0 && c.u_c == Vector3::zeros())
    );
    // An obstacle inside d_r of drone 0 only.
    let out = run(&l, &far, &[Vector3::new(0.2, 0.0, 1.0)], 0.0);
    assert_eq!(out[0].gamma, 0.0);
    assert_eq!(out[1].gamma, 1.0);
    assert!(out[0].u_c.x < 0.0, "pushed away from the obstacle at +x");
    // In the cautionary ring: strictly between 0 and 1, and weakly attracted.
    let out = run(&l, &far, &[Vector3::new(0.55, 0.0, 1.0)], 0.0);
    assert!(out[0].gamma > 0.0 && out[0].gamma < 1.0);
    assert!(out[0].u_c.x > 0.0);
}

#[test]
fn obstacles_stay_out_of_the_consensus() {
    let l = law(2, 1, vec![Vector3::zeros(); 2], Shape::Constant);
    let d = [at([1.0, 0.0, 1.0]), at([-1.0, 0.0, 1.0])];
    let a = run(&l, &d, &[Vector3::new(20.0, 0.0, 0.0)], 0.0);
    let b = run(&l, &d, &[Vector3::new(-40.0, 3.0, 0.0)], 0.0);
    assert_eq!(a, b);
}

#[test]
fn coincident_objects_get_a_finite_push() {
    let l = law(2, 1, vec![Vector3::zeros(); 2], Shape::Constant);
    let out = run(
        &l,
        &[at([0.0, 0.0, 1.0]), at([0.0, 0.0, 1.0])],
        &[Vector3::new(0.0, 0.0, 1.0)],
        0.0,
    );
    for c in &out {
        assert!(c.u.iter().all(|v| v.is_finite()));
        assert!(c.u_c.norm() > 0.0);
    }
    assert!(
        out[0].u_c.x != out[1].u_c.x,
        "the two drones are pushed apart"
    );
}

#[test]
fn formation_term_is_the_linear_consensus_law_when_alone() {
    // One leader, far from everything: u = -gamma_p e_p - gamma_v e_v exactly.
    let l = law(1, 0, vec![Vector3::new(0.4, 0.45, 0.0)], Shape::Constant);
    let s = DroneState {
        p: Vector3::new(1.0, 2.0, 0.5),
        v: Vector3::new(0.1, 0.0, -0.2),
    };
    let out = run(&l, &[s], &[], 3.0);
    let e_p = s.p - Vector3::new(0.4, 0.45, 1.0);
    let expected = -e_p * 2.0 - s.v * 3.0;
    assert!(
        (out[0].u - expected).norm() < 1e-12,
        "{:?} vs {expected:?}",
        out[0].u
    );
}

#[test]
fn snapshot_of_the_wrong_size_is_an_error() {
    let l = law(2, 1, vec![Vector3::zeros(); 2], Shape::Constant);
    let err = l
        .inputs(
            &Snapshot {
                t: 0.0,
                drones: &[at([0.0; 3])],
                obstacles: &[],
            },
            &mut Workspace::new(),
            &mut Vec::new(),
        )
        .unwrap_err();
    assert!(matches!(err, LawError::Snapshot { got_drones: 1, .. }));
}

#[test]
fn pair_overrides_apply_both_ways() {
    let n = 2;
    let mut zones = ZoneTable::uniform(n, Zones::PAPER).unwrap();
    let wide = Zones {
        d_r: 1.0,
        d_c: 1.5,
        ..Zones::PAPER
    };
    zones.set_pair(0, 1, wide).unwrap();
    assert_eq!(zones.get(1, 0), &wide);
    assert_eq!(zones.max_d_c(), 1.5);
    let l = FormationLaw::new(LawSpec {
        graph: Graph::complete(n, 1.0).unwrap(),
        knows_reference: vec![true, false],
        offsets: vec![Vector3::zeros(); n],
        shape: Shape::Constant,
        reference: hold_at([0.0; 3]),
        zones,
        gains: Gains::PAPER,
        obstacles: 0,
    })
    .unwrap();
    let out = run(&l, &[at([0.0; 3]), at([0.9, 0.0, 0.0])], &[], 0.0);
    assert_eq!(
        out[0].gamma, 0.0,
        "0.9 m is inside the overridden d_r of 1 m"
    );
    assert!(matches!(
        ZoneTable::uniform(
            1,
            Zones {
                d_r: 1.0,
                d_c: 0.5,
                ..Zones::PAPER
            }
        ),
        Err(LawError::Zones { .. })
    ));
}

fn scene() -> impl Strategy<Value = (Vec<DroneState>, Vec<Vector3<f64>>, f64, u8)> {
    let state = (
        prop::array::uniform3(-1.5f64..1.5),
        prop::array::uniform3(-1.0f64..1.0),
    )
        .prop_map(|(p, v)| DroneState {
            p: Vector3::from(p),
            v: Vector3::from(v),
        });
    (
        prop::collection::vec(state, 1..40),
        prop::collection::vec(
            prop::array::uniform3(-1.5f64..1.5).prop_map(Vector3::from),
            0..4,
        ),
        0.0f64..10.0,
        0u8..3,
    )
}

fn shape_of(k: u8) -> Shape {
    match k {
        0 => Shape::Constant,
        1 => Shape::Rotating {
            rate_deg_s: 20.0,
            axis: [0.0, 0.0, 1.0],
        },
        _ => Shape::Scaling {
            amplitude: 0.3,
            period_s: 4.0,
        },
    }
}

proptest! {
    /// The grid finds exactly the neighbours the double sum does: inputs equal to the bit.
    #[test]
    fn grid_equals_direct_sum((drones, obstacles, t, shape) in scene()) {
        let n = drones.len();
        let offsets: Vec<Vector3<f64>> = (0..n).map(|i| Vector3::new(i as f64 * 0.3, 0.0, 0.0)).collect();
        let l = law(n, obstacles.len(), offsets, shape_of(shape));
        let snap = Snapshot { t, drones: &drones, obstacles: &obstacles };
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let mut ws = Workspace::new();
        l.inputs(&snap, &mut ws, &mut a).unwrap();
        l.inputs_direct(&snap, &mut ws, &mut b).unwrap();
        prop_assert_eq!(a, b);
    }

    /// Every input is finite, and Gamma is in [0, 1].
    #[test]
    fn inputs_are_finite_and_gamma_bounded((drones, obstacles, t, shape) in scene()) {
        let n = drones.len();
        let l = law(n, obstacles.len(), vec![Vector3::zeros(); n], shape_of(shape));
        for c in run(&l, &drones, &obstacles, t) {
            prop_assert!(c.u.iter().all(|v| v.is_finite()));
            prop_assert!((0.0..=1.0).contains(&c.gamma));
        }
    }

    /// u_c points away from the only neighbour when it is inside d_r.
    #[test]
    fn u_c_repels_inside_d_r(dir in prop::array::uniform3(-1.0f64..1.0), s in 0.01f64..0.99) {
        let dir = Vector3::from(dir);
        prop_assume!(dir.norm() > 1e-3);
        let l = law(2, 0, vec![Vector3::zeros(); 2], Shape::Constant);
        let other = dir.normalize() * (s * Zones::PAPER.d_r);
        let out = run(&l, &[at([0.0; 3]), DroneState { p: other, v: Vector3::zeros() }], &[], 0.0);
        prop_assert!(out[0].u_c.dot(&other) < 0.0);
        prop_assert_eq!(out[0].gamma, 0.0);
    }
}

#[test]
fn nan_in_a_snapshot_is_an_error_naming_the_object() {
    let l = law(2, 1, vec![Vector3::zeros(); 2], Shape::Constant);
    let mut d = [at([0.0; 3]), at([1.0, 0.0, 0.0])];
    d[1].v.y = f64::NAN;
    let err = l
        .inputs(
            &Snapshot {
                t: 0.0,
                drones: &d,
                obstacles: &[Vector3::zeros()],
            },
            &mut Workspace::new(),
            &mut Vec::new(),
        )
        .unwrap_err();
    assert_eq!(err, LawError::NotFinite { object: 1 });
    let d = [at([0.0; 3]), at([1.0, 0.0, 0.0])];
    let err = l
        .inputs(
            &Snapshot {
                t: 0.0,
                drones: &d,
                obstacles: &[Vector3::new(f64::NAN, 0.0, 0.0)],
            },
            &mut Workspace::new(),
            &mut Vec::new(),
        )
        .unwrap_err();
    assert_eq!(err, LawError::NotFinite { object: 2 });
}

/// u_f written out literally from formation-law.md, for a ring of three drones with one
/// leader, a rotating shape and a moving reference, far from each other (Gamma = 1).
#[test]
fn formation_term_matches_the_spec_written_out() {
    let offsets = vec![
        Vector3::new(3.0, 0.0, 0.0),
        Vector3::new(-3.0, 2.0, 0.0),
        Vector3::new(0.0, -4.0, 1.0),
    ];
    let shape = Shape::Rotating {
        rate_deg_s: 30.0,
        axis: [0.0, 0.0, 1.0],
    };
    let reference = Reference::new(
        [1.0, 2.0, 3.0],
        &[LegSpec {
            to: Some([11.0, 2.0, 3.0]),
            until: 10.0,
        }],
    )
    .unwrap();
    let gains = Gains {
        gamma_p: 1.7,
        gamma_v: 2.9,
        ..Gains::PAPER
    };
    let graph = Graph::from_edges(3, &[(0, 1, 0.5), (1, 2, 2.0), (2, 0, 1.5)]).unwrap();
    let l = FormationLaw::new(LawSpec {
        graph: graph.clone(),
        knows_reference: vec![false, true, false],
        offsets: offsets.clone(),
        shape,
        reference: reference.clone(),
        zones: ZoneTable::uniform(3, Zones::PAPER).unwrap(),
        gains,
        obstacles: 0,
    })
    .unwrap();
    let t = 2.5;
    let drones = [
        DroneState {
            p: Vector3::new(5.0, 4.0, 3.5),
            v: Vector3::new(0.3, -0.2, 0.1),
        },
        DroneState {
            p: Vector3::new(-2.0, 6.0, 2.0),
            v: Vector3::new(-0.5, 0.4, 0.0),
        },
        DroneState {
            p: Vector3::new(3.0, -3.0, 5.0),
            v: Vector3::new(0.0, 0.0, -0.3),
        },
    ];
    let out = run(&l, &drones, &[], t);
    let r = reference.at(t);
    let f: Vec<ShapeState> = offsets.iter().map(|o| shape.eval(o, t)).collect();
    let e_p: Vec<Vector3<f64>> = (0..3).map(|i| drones[i].p - f[i].p - r.p).collect();
    let e_v: Vec<Vector3<f64>> = (0..3).map(|i| drones[i].v - f[i].v - r.v).collect();
    let delta = [0.0, 1.0, 0.0];
    for i in 0..3 {
        let mut sp = e_p[i] * delta[i];
        let mut sv = e_v[i] * delta[i];
        for j in 0..3 {
            sp += (e_p[i] - e_p[j]) * graph.weight(i, j);
            sv += (e_v[i] - e_v[j]) * graph.weight(i, j);
        }
        let expected = f[i].a - sp * gains.gamma_p - sv * gains.gamma_v;
        assert_eq!(out[i].gamma, 1.0);
        assert!(
            (out[i].u_f - expected).norm() < 1e-12,
            "drone {i}: {:?} vs {expected:?}",
            out[i].u_f
        );
        assert!(f[i].a.norm() > 0.1, "the feed-forward is exercised");
    }
}
