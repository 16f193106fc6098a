//! The collision-free formation law of Nguyen, Lee, Nguyen and Hong, as stated in
//! `formation-law.md`: potentials, reference, formation shapes, graph, neighbour grid and the
//! per-drone input. Pure code: no clock, no I/O.

pub mod control;
pub mod graph;
pub mod grid;
pub mod potential;
pub mod reference;
pub mod shape;

pub use control::{
    Command, DroneState, FormationLaw, Gains, LawError, LawSpec, Snapshot, Workspace, ZoneTable,
};
pub use graph::{Graph, GraphError};
pub use potential::Zones;
pub use reference::{LegSpec, RefState, Reference, ReferenceError};
pub use shape::{Shape, ShapeState};

#[cfg(test)]
mod tests;
