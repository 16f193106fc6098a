//! The filter as the law's next stage: one call per tick from the law's commands to the
//! commands to send, with the buffers it needs. The flight, `replay` and `replay --set` all
//! run it, so that the three compute the same numbers.

use nalgebra::Vector3;

use super::{Filter, Outcome, Scene, Separation, Spread};
use crate::law::{Command, DroneState, FormationLaw};

/// The separation filter after a formation law.
#[derive(Debug, Clone)]
pub struct Stage {
    filter: Filter,
    u_law: Vec<Vector3<f64>>,
    goals: Vec<Vector3<f64>>,
    goal_v: Vec<Vector3<f64>>,
    gamma: Vec<f64>,
    obstacles: Vec<DroneState>,
    fence: Option<(Vector3<f64>, Vector3<f64>)>,
    out: Outcome,
}

impl Stage {
    /// A stage with `config` that keeps the agents inside `fence` (lowest and highest
    /// corners), the mission's geofence.
    pub fn new(config: Separation, fence: Option<(Vector3<f64>, Vector3<f64>)>) -> Stage {
        Stage {
            filter: Filter::new(config),
            u_law: Vec::new(),
            goals: Vec::new(),
            goal_v: Vec::new(),
            gamma: Vec::new(),
            obstacles: Vec::new(),
            fence,
            out: Outcome::default(),
        }
    }

    /// The outcome of the last [`Stage::run`].
    pub fn outcome(&self) -> &Outcome {
        &self.out
    }

    /// The commands to send at law time `t`, given the law's `commands` for `agents`
    /// (`controlled`: flying the law) among obstacles at `obstacles` moving at `obstacle_v`
    /// (one velocity per obstacle); `spreads`: where each object may be around its point
    /// (agents first, then obstacles; empty: all points).
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        law: &FormationLaw,
        t: f64,
        agents: &[DroneState],
        controlled: &[bool],
        commands: &[Command],
        obstacles: &[Vector3<f64>],
        obstacle_v: &[Vector3<f64>],
        spreads: &[Spread],
    ) -> &Outcome {
        self.u_law.clear();
        self.u_law.extend(commands.iter().map(|c| c.u));
        self.goals.clear();
        self.goal_v.clear();
        for i in 0..agents.len() {
            let (p, v) = law.spot_state(i, t);
            self.goals.push(p);
            self.goal_v.push(v);
        }
        self.gamma.clear();
        self.gamma.extend(commands.iter().map(|c| c.gamma));
        self.obstacles.clear();
        self.obstacles.extend(
            obstacles
                .iter()
                .zip(obstacle_v)
                .map(|(p, v)| DroneState { p: *p, v: *v }),
        );
        self.filter.apply(
            &Scene {
                agents,
                controlled,
                obstacles: &self.obstacles,
                u_law: &self.u_law,
                goals: &self.goals,
                goal_v: &self.goal_v,
                gamma: &self.gamma,
                fence: self.fence,
                spreads,
            },
            &mut self.out,
        );
        &self.out
    }
}
