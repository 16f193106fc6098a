//! Link URIs: which transport reaches a drone. `radio://` is a Crazyradio, `sim://` the
//! in-process simulator with the same address parts, `udp://` a simulator (or CrazySim) in
//! another process. The transport is chosen from this and nowhere else.

use std::fmt;
use std::str::FromStr;

/// Crazyradio data rates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataRate {
    /// 250 kbit/s.
    R250K,
    /// 1 Mbit/s.
    R1M,
    /// 2 Mbit/s.
    R2M,
}

impl DataRate {
    fn as_str(self) -> &'static str {
        match self {
            DataRate::R250K => "250K",
            DataRate::R1M => "1M",
            DataRate::R2M => "2M",
        }
    }
}

/// The address parts shared by `radio://` and `sim://`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RadioAddress {
    /// Which dongle (0 = the first found).
    pub dongle: u8,
    /// Channel 0..=125 (2400 + channel MHz).
    pub channel: u8,
    /// Air data rate.
    pub rate: DataRate,
    /// 5-byte address, most significant byte first as written (E7E7E7E7E7 by default).
    pub address: [u8; 5],
}

/// A parsed link URI.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum LinkUri {
    /// A real Crazyradio.
    Radio(RadioAddress),
    /// The in-process simulator.
    Sim(RadioAddress),
    /// A UDP endpoint `host:port`.
    Udp {
        /// Host name or address.
        host: String,
        /// Port.
        port: u16,
    },
}

/// Why a string is not a link URI.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "`{uri}` is not a link URI: {reason} (expected radio://DONGLE/CHANNEL/RATE/ADDRESS, sim://... or udp://HOST:PORT)"
)]
pub struct UriError {
    /// The string.
    pub uri: String,
    /// What is wrong.
    pub reason: String,
}

fn err(uri: &str, reason: impl Into<String>) -> UriError {
    UriError {
        uri: uri.to_string(),
        reason: reason.into(),
    }
}

fn parse_radio(uri: &str, rest: &str) -> Result<RadioAddress, UriError> {
    let rest = rest.split('?').next().unwrap_or_default();
    let parts: Vec<&str> = rest.split('/').collect();
    if parts.len() < 3 || parts.len() > 4 {
        return Err(err(
            uri,
            "needs DONGLE/CHANNEL/RATE with an optional /ADDRESS",
        ));
    }
    let dongle = parts[0]
        .parse::<u8>()
        .map_err(|_| err(uri, format!("dongle `{}` is not a number", parts[0])))?;
    let channel = parts[1]
        .parse::<u8>()
        .ok()
        .filter(|c| *c <= 125)
        .ok_or_else(|| err(uri, format!("channel `{}` is not 0..=125", parts[1])))?;
    let rate = match parts[2].to_ascii_uppercase().as_str() {
        "250K" => DataRate::R250K,
        "1M" => DataRate::R1M,
        "2M" => DataRate::R2M,
        other => return Err(err(uri, format!("rate `{other}` is not 250K, 1M or 2M"))),
    };
    let mut address = [0xE7; 5];
    if let Some(a) = parts.get(3) {
        if a.len() != 10 || !a.chars().all(|c| c.is_ascii_hexdigit()) {
            return Err(err(uri, format!("address `{a}` is not 10 hex digits")));
        }
        for (k, byte) in address.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&a[2 * k..2 * k + 2], 16)
                .map_err(|_| err(uri, "bad address"))?;
        }
    }
    Ok(RadioAddress {
        dongle,
        channel,
        rate,
        address,
    })
}

impl FromStr for LinkUri {
    type Err = UriError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(rest) = s.strip_prefix("radio://") {
            Ok(LinkUri::Radio(parse_radio(s, rest)?))
        } else if let Some(rest) = s.strip_prefix("sim://") {
            Ok(LinkUri::Sim(parse_radio(s, rest)?))
        } else if let Some(rest) = s.strip_prefix("udp://") {
            let (host, port) = rest
                .rsplit_once(':')
                .ok_or_else(|| err(s, "needs HOST:PORT"))?;
            if host.is_empty() {
                return Err(err(s, "the host is empty"));
            }
            let port = port
                .parse::<u16>()
                .ok()
                .filter(|p| *p > 0)
                .ok_or_else(|| err(s, format!("port `{port}` is not 1..=65535")))?;
            Ok(LinkUri::Udp {
                host: host.to_string(),
                port,
            })
        } else {
            Err(err(s, "unknown scheme"))
        }
    }
}

impl fmt::Display for RadioAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}/{}/{}/",
            self.dongle,
            self.channel,
            self.rate.as_str()
        )?;
        for b in self.address {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Display for LinkUri {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkUri::Radio(a) => write!(f, "radio://{a}"),
            LinkUri::Sim(a) => write!(f, "sim://{a}"),
            LinkUri::Udp { host, port } => write!(f, "udp://{host}:{port}"),
        }
    }
}

impl LinkUri {
    /// The simulator URI with the same address: `radio://` becomes `sim://`, others stay.
    pub fn to_sim(&self) -> LinkUri {
        match self {
            LinkUri::Radio(a) => LinkUri::Sim(*a),
            other => other.clone(),
        }
    }
}

impl RadioAddress {
    /// The simulator's address with the same parts.
    pub fn to_sim(&self) -> cfbridge_sim::link::SimAddress {
        cfbridge_sim::link::SimAddress {
            radio: self.dongle,
            channel: self.channel,
            address: self.address,
        }
    }
}

impl LinkUri {
    /// Where the simulator puts the drone this URI names: the address parts of a `radio://`
    /// or `sim://` URI; for `udp://` (no address of its own) E7E7E7E7xx with xx = `index`, on
    /// virtual radio `index`.
    pub fn sim_address(&self, index: u8) -> cfbridge_sim::link::SimAddress {
        match self {
            LinkUri::Radio(a) | LinkUri::Sim(a) => a.to_sim(),
            // A UDP endpoint has no radio to share: each gets a radio of its own.
            LinkUri::Udp { .. } => cfbridge_sim::link::SimAddress {
                radio: index,
                channel: 80,
                address: [0xE7, 0xE7, 0xE7, 0xE7, index],
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints_every_scheme() {
        let u: LinkUri = "radio://0/80/2M/E7E7E7E701".parse().unwrap();
        let LinkUri::Radio(a) = &u else { panic!() };
        assert_eq!((a.channel, a.rate, a.address[4]), (80, DataRate::R2M, 0x01));
        assert_eq!(u.to_string(), "radio://0/80/2M/E7E7E7E701");
        assert_eq!(u.to_sim().to_string(), "sim://0/80/2M/E7E7E7E701");
        let u: LinkUri = "radio://1/10/250k".parse().unwrap();
        assert_eq!(u.to_string(), "radio://1/10/250K/E7E7E7E7E7");
        let u: LinkUri = "udp://127.0.0.1:19850".parse().unwrap();
        assert_eq!(
            u,
            LinkUri::Udp {
                host: "127.0.0.1".into(),
                port: 19850
            }
        );
    }

    #[test]
    fn bad_uris_say_what_is_wrong() {
        for (s, why) in [
            ("radio://0/126/2M", "channel"),
            ("radio://0/80/3M", "rate"),
            ("radio://x/80/2M", "dongle"),
            ("radio://0/80/2M/E7E7", "address"),
            ("udp://localhost", "HOST:PORT"),
            ("udp://h:0", "port"),
            ("usb://0", "scheme"),
        ] {
            let e = s.parse::<LinkUri>().unwrap_err();
            assert!(e.to_string().contains(why), "{s}: {e}");
        }
    }
}
