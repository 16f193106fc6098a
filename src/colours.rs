//! The agents' colours, shared by the report's figures and the Foxglove scene so that a drone
//! has the same colour in both: Tableau's ten without its red and grey, which the figures
//! keep for the zone lines.

/// RGB, agent 0 first.
pub const AGENTS: [(u8, u8, u8); 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
];
