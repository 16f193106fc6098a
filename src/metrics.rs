//! The numbers of a flight, from its positions: one pure accumulator that the live flight
//! (its summary) and `cfbridge report` (from a recording) both feed tick by tick, so the two
//! can never disagree on what "smallest distance" or "in formation" means.

use nalgebra::Vector3;
use serde::Serialize;

use crate::law::{DroneState, FormationLaw};

/// Centre-to-centre distance below which two Crazyflies 2.1 touch, m (92 mm motor to motor).
pub const COLLISION_DISTANCE: f64 = 0.1;

/// Largest agent error that counts as "in formation", m.
pub const FORMATION_TOLERANCE: f64 = 0.05;

/// Distances, formation errors and speeds over the law phase.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FlightMetrics {
    /// Smallest distance between two agents during the law phase, m.
    pub min_pair_distance_m: f64,
    /// That pair and the law time, s.
    pub min_pair: (String, String, f64),
    /// Smallest distance from an agent to an obstacle, m.
    pub min_obstacle_distance_m: f64,
    /// First law time at which every agent flying the law was within [`FORMATION_TOLERANCE`]
    /// of its spot, s.
    pub formation_time_s: Option<f64>,
    /// Largest agent error just before the reference first moves, m.
    pub error_before_first_move_m: Option<f64>,
    /// Largest agent error at the last tick at which an agent flew the law, m.
    pub final_formation_error_m: f64,
    /// Fastest agent, m/s.
    pub max_speed_mps: f64,
    /// Pairs of agents that came closer than [`COLLISION_DISTANCE`].
    pub pairs_below_collision_distance: usize,
    #[serde(skip)]
    names: Vec<String>,
    #[serde(skip)]
    first_move: Option<f64>,
    #[serde(skip)]
    touched: Vec<bool>,
}

impl FlightMetrics {
    /// Nothing seen yet, for the agents `names` of `law`.
    pub fn new(law: &FormationLaw, names: &[String]) -> Self {
        let n = names.len();
        FlightMetrics {
            min_pair_distance_m: f64::INFINITY,
            min_pair: (String::new(), String::new(), 0.0),
            min_obstacle_distance_m: f64::INFINITY,
            formation_time_s: None,
            error_before_first_move_m: None,
            final_formation_error_m: 0.0,
            max_speed_mps: 0.0,
            pairs_below_collision_distance: 0,
            names: names.to_vec(),
            first_move: law
                .reference()
                .legs()
                .find(|(_, _, v)| v.norm() > 0.0)
                .map(|(t0, _, _)| t0),
            touched: vec![false; n * n],
        }
    }

    /// One tick at law time `t`: the agents' states, the obstacles, and which agents fly
    /// (the others do not count towards the formation error).
    pub fn observe(
        &mut self,
        law: &FormationLaw,
        t: f64,
        states: &[DroneState],
        obstacles: &[Vector3<f64>],
        active: &[bool],
    ) {
        let n = states.len().min(self.names.len());
        for i in 0..n {
            self.max_speed_mps = self.max_speed_mps.max(states[i].v.norm());
            for j in i + 1..n {
                let d = (states[i].p - states[j].p).norm();
                if d < self.min_pair_distance_m {
                    self.min_pair_distance_m = d;
                    self.min_pair = (self.names[i].clone(), self.names[j].clone(), t);
                }
                if d < COLLISION_DISTANCE && !self.touched[i * n + j] {
                    self.touched[i * n + j] = true;
                    self.pairs_below_collision_distance += 1;
                }
            }
            for o in obstacles {
                self.min_obstacle_distance_m =
                    self.min_obstacle_distance_m.min((states[i].p - o).norm());
            }
        }
        let flying: Vec<usize> = (0..n)
            .filter(|&i| active.get(i).copied().unwrap_or(true))
            .collect();
        if flying.is_empty() {
            // Nobody flies the law: no formation to measure at this tick.
            return;
        }
        let worst = flying
            .iter()
            .map(|&i| (states[i].p - law.spot(i, t)).norm())
            .fold(0.0, f64::max);
        if worst <= FORMATION_TOLERANCE && self.formation_time_s.is_none() {
            self.formation_time_s = Some(t);
        }
        if let Some(t_move) = self.first_move
            && t < t_move
        {
            self.error_before_first_move_m = Some(worst);
        }
        self.final_formation_error_m = worst;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::{Gains, Graph, LawSpec, LegSpec, Reference, Shape, ZoneTable, Zones};

    /// Two agents whose spots are 1 m apart on x around (0, 0, 1), held for 10 s.
    fn law() -> FormationLaw {
        FormationLaw::new(LawSpec {
            graph: Graph::complete(2, 1.0).unwrap(),
            knows_reference: vec![true, false],
            offsets: vec![Vector3::new(-0.5, 0.0, 0.0), Vector3::new(0.5, 0.0, 0.0)],
            shape: Shape::Constant,
            reference: Reference::new(
                [0.0, 0.0, 1.0],
                &[LegSpec {
                    to: None,
                    until: 10.0,
                }],
            )
            .unwrap(),
            zones: ZoneTable::uniform(2, Zones::PAPER).unwrap(),
            gains: Gains::PAPER,
            obstacles: 1,
        })
        .unwrap()
    }

    fn at(x: [f64; 2], vx: f64) -> Vec<DroneState> {
        x.iter()
            .map(|&x| DroneState {
                p: Vector3::new(x, 0.0, 1.0),
                v: Vector3::new(vx, 0.0, 0.0),
            })
            .collect()
    }

    #[test]
    fn keeps_the_closest_pair_the_formation_time_and_counts_each_touching_pair_once() {
        let l = law();
        let names = vec!["a".to_string(), "b".to_string()];
        let mut m = FlightMetrics::new(&l, &names);
        let ob = [Vector3::new(0.0, 2.0, 1.0)];
        m.observe(&l, 0.0, &at([-0.03, 0.03], 0.2), &ob, &[true, true]);
        m.observe(&l, 0.1, &at([-0.02, 0.02], 0.5), &ob, &[true, true]);
        m.observe(&l, 0.2, &at([-0.3, 0.3], 0.1), &ob, &[true, true]);
        m.observe(&l, 0.3, &at([-0.51, 0.52], 0.0), &ob, &[true, true]);
        m.observe(&l, 0.4, &at([-0.5, 0.5], 0.0), &ob, &[true, true]);
        assert!((m.min_pair_distance_m - 0.04).abs() < 1e-12);
        assert_eq!(m.min_pair, ("a".into(), "b".into(), 0.1));
        assert_eq!(m.pairs_below_collision_distance, 1);
        assert_eq!(m.formation_time_s, Some(0.3));
        assert!(m.final_formation_error_m < 1e-12);
        assert!((m.max_speed_mps - 0.5).abs() < 1e-12);
        assert!((m.min_obstacle_distance_m - 0.02f64.hypot(2.0)).abs() < 1e-12);
        // Never moves: there is no "before the first move".
        assert_eq!(m.error_before_first_move_m, None);
    }

    #[test]
    fn an_agent_that_does_not_fly_does_not_hold_up_the_formation() {
        let l = law();
        let names = vec!["a".to_string(), "b".to_string()];
        let mut m = FlightMetrics::new(&l, &names);
        m.observe(&l, 1.0, &at([-0.5, 3.0], 0.0), &[], &[true, false]);
        assert_eq!(m.formation_time_s, Some(1.0));
    }

    #[test]
    fn a_tick_where_nobody_flies_says_nothing_about_the_formation() {
        let l = law();
        let names = vec!["a".to_string(), "b".to_string()];
        let mut m = FlightMetrics::new(&l, &names);
        m.observe(&l, 1.0, &at([-0.9, 3.0], 0.0), &[], &[true, true]);
        m.observe(&l, 2.0, &at([-0.9, 3.0], 0.0), &[], &[false, false]);
        assert_eq!(
            m.formation_time_s, None,
            "both were landing, not in formation"
        );
        assert!((m.final_formation_error_m - 2.5).abs() < 1e-12);
        // Distances still count.
        assert!((m.min_pair_distance_m - 3.9).abs() < 1e-12);
    }
}
