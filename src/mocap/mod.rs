//! Motion capture: the wire protocols of the systems labs fly Crazyflies under, as sans-I/O
//! codecs of our own (no vendor SDK). So far VRPN ([`vrpn`]: Vicon Tracker, OptiTrack
//! Motive); NatNet and Qualisys RT follow, then the position source on tokio sockets, the
//! simulator's servers and the forwarding of poses to the drones (issue 12).

pub mod vrpn;
pub mod vrpn_server;
