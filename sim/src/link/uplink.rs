//! What waits to go up one link, pure: a bounded queue in which a new setpoint replaces one
//! still waiting behind everything else, so that a drone always gets the newest command and a
//! radio that cannot keep up shows up as replaced setpoints and, for other packets, as an
//! error, never as a queue that grows and delays every command after it.
//!
//! crazyflie-link 0.5.1 queues every packet without bound (a flume channel per link), so on a
//! loaded dongle a 100 Hz stream of setpoints waits longer and longer: each one is flown late
//! and a landing command waits behind them all. The ground station's own radio link
//! (`station::radio_link`) and the simulated radio's host side ([`super::world`]) both queue
//! through this.
//!
//! A setpoint replaces the newest setpoint waiting only when nothing but independent packets
//! (external positions, the watchdog's keepalive) waits behind it, so no packet whose order
//! matters is ever overtaken (a stop, the notification that setpoints stop, and the
//! high-level landing after them keep their order), and a 100 Hz stream of external
//! positions between the setpoints does not keep them from merging.

use std::collections::VecDeque;

/// The most packets one link holds waiting: at 100 Hz with a log block or two, a second of
/// a stalled radio's TOC and parameter traffic (which crazyflie-lib sends one request at a
/// time), and far more than a healthy link ever holds.
pub const UPLINK_CAPACITY: usize = 64;

/// What a packet is, for the uplink.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PacketKind {
    /// A setpoint that only says where to go (commander port 3 channel 0 with a thrust,
    /// generic commander port 7 channel 0 but the stop): only the newest matters, the
    /// firmware keeps only the last one it got. The zero-thrust setpoint that unlocks the
    /// commander's thrust lock and the stop setpoint are not: each must arrive.
    Setpoint,
    /// A packet whose order among setpoints does not matter, each sent: an external position
    /// or pose (localization port 6: channel 0, the packed positions on channel 2, the pose and
    /// the packed poses on channel 1), the emergency-stop watchdog's keepalive (supervisor
    /// port 9, channel 1, command 4). A setpoint replaces one waiting behind these.
    Independent,
    /// Everything else: sent in order, each one.
    Other,
}

impl PacketKind {
    /// The kind of the CRTP packet `bytes` (header first; the safelink bits are ignored).
    pub fn of(bytes: &[u8]) -> PacketKind {
        let Some(&header) = bytes.first() else {
            return PacketKind::Other;
        };
        let (port, channel) = (header >> 4, header & 0x03);
        // 0xFF (the null packet) is port 15 channel 3: Other.
        match (port, channel, &bytes[1..]) {
            // roll, pitch, yaw (f32 each), thrust (u16), little-endian.
            (3, 0, [_, _, _, _, _, _, _, _, _, _, _, _, lo, hi, ..]) if (*lo, *hi) != (0, 0) => {
                PacketKind::Setpoint
            }
            // The type first; 0 is the stop.
            (7, 0, [kind, ..]) if *kind != 0 => PacketKind::Setpoint,
            (6, 0 | 2, [_, ..]) | (6, 1, [8 | 9, ..]) | (9, 1, [4]) => PacketKind::Independent,
            _ => PacketKind::Other,
        }
    }
}

/// Why a packet was not queued.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UplinkError {
    /// The queue is full of packets that are not setpoints: the radio does not keep up.
    #[error("the link's uplink holds {capacity} packets already: the radio does not keep up")]
    Full {
        /// How many it holds.
        capacity: usize,
        /// The packet refused, handed back (to try again without a copy).
        bytes: Vec<u8>,
    },
}

/// What [`Uplink::push`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pushed {
    /// Queued at the end.
    Queued,
    /// It replaced the setpoint waiting at the end, which will not be sent.
    Replaced,
}

/// One link's waiting packets, each with a tag of the caller's (the simulator: when it was
/// handed over).
#[derive(Debug, Clone)]
pub struct Uplink<T = ()> {
    queue: VecDeque<(T, Vec<u8>)>,
    capacity: usize,
    replaced: u64,
}

impl<T> Default for Uplink<T> {
    fn default() -> Self {
        Uplink::new(UPLINK_CAPACITY)
    }
}

impl<T> Uplink<T> {
    /// An empty uplink that holds at most `capacity` packets (at least one).
    pub fn new(capacity: usize) -> Self {
        Uplink {
            queue: VecDeque::new(),
            capacity: capacity.max(1),
            replaced: 0,
        }
    }

    /// Queues `bytes` with `tag`. A setpoint replaces the setpoint waiting at the end (whose
    /// tag it keeps: it takes that one's place), if
    /// `replaceable` says that one may still be replaced (the simulator's link task may have
    /// taken it already); a full queue takes a setpoint in place of its oldest setpoint, and
    /// refuses anything else.
    pub fn push_with(
        &mut self,
        tag: T,
        bytes: Vec<u8>,
        replaceable: impl Fn(&T) -> bool,
    ) -> Result<Pushed, UplinkError> {
        let setpoint = PacketKind::of(&bytes) == PacketKind::Setpoint;
        // The newest setpoint waiting with only independent packets behind it.
        let waiting = self
            .queue
            .iter_mut()
            .rev()
            .find(|(_, b)| PacketKind::of(b) != PacketKind::Independent)
            .filter(|(t, b)| PacketKind::of(b) == PacketKind::Setpoint && replaceable(t));
        if setpoint && let Some(last) = waiting {
            // In its place: with its tag (the simulator: when it reached the queue).
            last.1 = bytes;
            self.replaced += 1;
            return Ok(Pushed::Replaced);
        }
        if self.queue.len() >= self.capacity {
            let oldest = self
                .queue
                .iter()
                .position(|(t, b)| PacketKind::of(b) == PacketKind::Setpoint && replaceable(t));
            match oldest {
                Some(k) if setpoint => {
                    self.queue.remove(k);
                    self.replaced += 1;
                }
                _ => {
                    return Err(UplinkError::Full {
                        capacity: self.capacity,
                        bytes,
                    });
                }
            }
        }
        self.queue.push_back((tag, bytes));
        Ok(Pushed::Queued)
    }

    /// Queues `bytes` with `tag` ([`Uplink::push_with`], any waiting setpoint replaceable).
    pub fn push(&mut self, tag: T, bytes: Vec<u8>) -> Result<Pushed, UplinkError> {
        self.push_with(tag, bytes, |_| true)
    }

    /// The next packet to send, taken off the queue.
    pub fn pop(&mut self) -> Option<(T, Vec<u8>)> {
        self.queue.pop_front()
    }

    /// The next packet to send, left in the queue.
    pub fn front(&self) -> Option<&(T, Vec<u8>)> {
        self.queue.front()
    }

    /// Packets waiting.
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    /// Whether nothing waits.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// Setpoints replaced by newer ones before they went up, since the link opened.
    pub fn replaced(&self) -> u64 {
        self.replaced
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Every packet waiting, in the order they go up.
    fn drained<T>(up: &mut Uplink<T>) -> Vec<Vec<u8>> {
        std::iter::from_fn(|| up.pop().map(|p| p.1)).collect()
    }

    /// A generic-commander velocity-world setpoint numbered `n` (port 7, channel 0).
    fn setpoint(n: u8) -> Vec<u8> {
        vec![0x70, 0x01, n]
    }

    #[test]
    fn packets_are_told_apart_by_port_and_channel_whatever_the_safelink_bits() {
        let rpyt = |header: u8, thrust: u16| {
            let mut b = vec![header];
            b.extend([0u8; 12]);
            b.extend(thrust.to_le_bytes());
            b
        };
        assert_eq!(PacketKind::of(&rpyt(0x30, 40000)), PacketKind::Setpoint);
        assert_eq!(PacketKind::of(&rpyt(0x3C, 1)), PacketKind::Setpoint);
        assert_eq!(PacketKind::of(&[0x70, 0x06]), PacketKind::Setpoint);
        assert_eq!(PacketKind::of(&[0x7C, 0x01]), PacketKind::Setpoint);
        // External positions (6/0), packed (6/2), a pose and packed poses (6/1 8 and 9), the
        // watchdog's keepalive (9/1 4).
        for free in [
            &[0x60u8, 1, 2][..],
            &[0x62, 1],
            &[0x61, 0x08, 1],
            &[0x61, 0x09, 1],
            &[0x91, 0x04],
        ] {
            assert_eq!(PacketKind::of(free), PacketKind::Independent, "{free:?}");
        }
        // The unlocking zero thrust, a short one, the stop setpoint, the setpoints-stop
        // notification (7/1), the high-level commander (8/0), the emergency stop (the
        // supervisor's 9/1 3 and the localization port's 6/1 3), arming (9/1 1), an empty
        // external position, parameters (2/x), the null packet.
        for other in [
            &rpyt(0x30, 0)[..],
            &[0x30, 0, 0],
            &[0x70, 0x00],
            &[0x71u8, 0x00][..],
            &[0x80, 0x07],
            &[0x91, 0x03],
            &[0x61, 0x03],
            &[0x91, 0x01, 0x01],
            &[0x60],
            &[0x22, 0x01],
            &[0xFF],
            &[],
        ] {
            assert_eq!(PacketKind::of(other), PacketKind::Other, "{other:?}");
        }
    }

    #[test]
    fn a_setpoint_replaces_the_setpoint_waiting_at_the_end_and_nothing_overtakes() {
        let mut up = Uplink::<()>::new(8);
        assert_eq!(up.push((), setpoint(1)), Ok(Pushed::Queued));
        assert_eq!(up.push((), setpoint(2)), Ok(Pushed::Replaced));
        // The stop notification then the landing: a later setpoint goes behind them.
        up.push((), vec![0x71, 0x00]).unwrap();
        up.push((), vec![0x80, 0x07, 0x00]).unwrap();
        assert_eq!(up.push((), setpoint(3)), Ok(Pushed::Queued));
        let order = drained(&mut up);
        assert_eq!(
            order,
            vec![
                setpoint(2),
                vec![0x71, 0x00],
                vec![0x80, 0x07, 0x00],
                setpoint(3)
            ]
        );
        assert_eq!(up.replaced(), 1);
    }

    #[test]
    fn a_setpoint_replaces_one_waiting_behind_external_positions_only() {
        let mut up = Uplink::<()>::new(8);
        let extpos = |n: u8| vec![0x60, n];
        up.push((), setpoint(1)).unwrap();
        up.push((), extpos(1)).unwrap();
        assert_eq!(up.push((), setpoint(2)), Ok(Pushed::Replaced));
        up.push((), extpos(2)).unwrap();
        up.push((), vec![0x71, 0x00]).unwrap();
        up.push((), extpos(3)).unwrap();
        // Behind the stop notification: queued after it.
        assert_eq!(up.push((), setpoint(3)), Ok(Pushed::Queued));
        let order = drained(&mut up);
        assert_eq!(
            order,
            vec![
                setpoint(2),
                extpos(1),
                extpos(2),
                vec![0x71, 0x00],
                extpos(3),
                setpoint(3)
            ]
        );
    }

    #[test]
    fn a_setpoint_the_caller_says_is_taken_is_not_replaced() {
        let mut up = Uplink::<u64>::new(8);
        up.push(10, setpoint(1)).unwrap();
        assert_eq!(
            up.push_with(20, setpoint(2), |&t| t > 15),
            Ok(Pushed::Queued)
        );
        assert_eq!(up.len(), 2);
        // Replaced in its place: the tag stays.
        assert_eq!(up.push(30, setpoint(3)), Ok(Pushed::Replaced));
        assert_eq!(up.pop(), Some((10, setpoint(1))));
        assert_eq!(up.pop(), Some((20, setpoint(3))));
    }

    #[test]
    fn a_full_uplink_refuses_other_packets_and_drops_its_oldest_setpoint_for_a_new_one() {
        let mut up = Uplink::<()>::new(3);
        up.push((), setpoint(1)).unwrap();
        up.push((), vec![0x22, 0x01]).unwrap();
        up.push((), vec![0x22, 0x02]).unwrap();
        assert_eq!(
            up.push((), vec![0x22, 0x03]),
            Err(UplinkError::Full {
                capacity: 3,
                bytes: vec![0x22, 0x03]
            })
        );
        assert_eq!(up.push((), setpoint(2)), Ok(Pushed::Queued));
        let order = drained(&mut up);
        assert_eq!(order, vec![vec![0x22, 0x01], vec![0x22, 0x02], setpoint(2)]);
        // Full of packets that are not setpoints: a setpoint is refused too.
        let mut up = Uplink::<()>::new(1);
        up.push((), vec![0x22, 0x01]).unwrap();
        assert!(up.push((), setpoint(1)).is_err());
    }

    proptest! {
        /// Whatever is pushed: never more than the capacity; every packet that is not a
        /// setpoint and was accepted goes up once, in order; a setpoint is never followed
        /// by another setpoint in the queue; the newest setpoint accepted is the last one
        /// that goes up.
        #[test]
        fn the_uplink_is_bounded_ordered_and_keeps_the_newest_setpoint(
            ops in prop::collection::vec((0u8..4, any::<u8>()), 0..200),
            capacity in 1usize..10,
        ) {
            let mut up = Uplink::<()>::new(capacity);
            let mut others = Vec::new();
            let mut newest = None;
            let mut sent = Vec::new();
            for (op, n) in ops {
                match op {
                    0 => {
                        if up.push((), setpoint(n)).is_ok() {
                            newest = Some(setpoint(n));
                        }
                    }
                    1 => {
                        if up.push((), vec![0x22, n]).is_ok() {
                            others.push(vec![0x22, n]);
                        }
                    }
                    2 => {
                        if up.push((), vec![0x60, n]).is_ok() {
                            others.push(vec![0x60, n]);
                        }
                    }
                    _ => sent.extend(up.pop().map(|p| p.1)),
                }
                prop_assert!(up.len() <= capacity);
                // No two setpoints with only independent packets between them.
                let kinds: Vec<PacketKind> = up
                    .queue
                    .iter()
                    .map(|p| PacketKind::of(&p.1))
                    .filter(|k| *k != PacketKind::Independent)
                    .collect();
                prop_assert!(!kinds.windows(2).any(|w| w == [PacketKind::Setpoint; 2]));
            }
            sent.extend(drained(&mut up));
            let sent_others: Vec<Vec<u8>> =
                sent.iter().filter(|b| PacketKind::of(b) != PacketKind::Setpoint).cloned().collect();
            prop_assert_eq!(sent_others, others);
            let last_setpoint = sent.iter().rev().find(|b| PacketKind::of(b) == PacketKind::Setpoint);
            prop_assert_eq!(last_setpoint, newest.as_ref());
        }
    }
}
