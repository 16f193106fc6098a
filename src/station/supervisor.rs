//! The firmware supervisor's `supervisor.info` bit field, by name (the firmware's order:
//! can be armed, armed, auto-arm, can fly, flying, tumbled, locked, crashed, then the
//! high-level commander's active, trajectory finished, disabled). Pure.

/// Bit names, from bit 0.
pub const BITS: [&str; 11] = [
    "can_be_armed",
    "armed",
    "auto_arm",
    "can_fly",
    "flying",
    "tumbled",
    "locked",
    "crashed",
    "hl_active",
    "hl_trajectory_finished",
    "hl_disabled",
];

/// Bit of "can fly": the supervisor lets the motors spin.
pub const CAN_FLY: u16 = 1 << 3;

/// The names of the bits set in `info`, in bit order; unknown bits as `bit12`.
pub fn flags(info: u16) -> Vec<String> {
    (0..16)
        .filter(|b| info & (1 << b) != 0)
        .map(|b| {
            BITS.get(b)
                .map_or_else(|| format!("bit{b}"), |s| s.to_string())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_every_set_bit_in_order() {
        assert!(flags(0).is_empty());
        assert_eq!(flags(0b1_1001), ["can_be_armed", "can_fly", "flying"]);
        assert_eq!(flags(CAN_FLY), ["can_fly"]);
        assert_eq!(flags(1 << 7 | 1 << 10), ["crashed", "hl_disabled"]);
        assert_eq!(flags(1 << 12), ["bit12"]);
    }
}
