//! The log and parameter tables of contents: which variables exist, their ids, types and the
//! TOC CRC. The CRC is the firmware's chain: over every entry in order, group-start entries
//! (type 0x81, the group's name) and group-stop entries (type 0x80, "stop_<group>") included,
//! crc = crc32(crc as 4 LE bytes, type byte with its flags, name without NUL).

use super::value::Kind;

/// Flag in a stored type byte: a core variable or parameter.
pub const CORE: u8 = 0x20;
/// Param flag: read-only.
pub const READ_ONLY: u8 = 0x40;
/// Param flag: has an extended type (persistent).
pub const EXTENDED: u8 = 0x10;

/// One TOC entry as the CRC sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Entry<'a> {
    /// Group name.
    pub group: &'a str,
    /// Variable name.
    pub name: &'a str,
    /// Stored type byte, flags included.
    pub type_byte: u8,
}

/// The firmware's TOC CRC of `entries` (whose groups must be contiguous).
pub fn crc<'a>(entries: impl IntoIterator<Item = Entry<'a>>) -> u32 {
    let mut crc = 0u32;
    let mut step = |type_byte: u8, name: &[u8]| {
        let mut h = crc32fast::Hasher::new();
        h.update(&crc.to_le_bytes());
        h.update(&[type_byte]);
        h.update(name);
        crc = h.finalize();
    };
    let mut current: Option<&str> = None;
    for e in entries {
        if current != Some(e.group) {
            if let Some(g) = current {
                step(0x80, format!("stop_{g}").as_bytes());
            }
            step(0x81, e.group.as_bytes());
            current = Some(e.group);
        }
        step(e.type_byte, e.name.as_bytes());
    }
    if let Some(g) = current {
        step(0x80, format!("stop_{g}").as_bytes());
    }
    crc
}

/// The item payload `[2, id u16, type, group\0, name\0]`, cut to 30 bytes.
pub fn item_reply(id: u16, type_byte: u8, group: &str, name: &str) -> Vec<u8> {
    let mut v = vec![2];
    v.extend(id.to_le_bytes());
    v.push(type_byte);
    v.extend(group.as_bytes());
    v.push(0);
    v.extend(name.as_bytes());
    v.push(0);
    v.truncate(30);
    v
}

/// Type byte of a log variable in the CRC (the TOC item reply masks it with 0x0F).
pub fn log_type_byte(kind: Kind, core: bool) -> u8 {
    kind.log_code() | if core { CORE } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_chains_over_groups() {
        // Computed by hand: zlib.crc32 of each chained buffer.
        let one = [Entry {
            group: "g",
            name: "a",
            type_byte: 7,
        }];
        let mut expect = 0u32;
        for (t, n) in [(0x81u8, "g"), (7, "a"), (0x80, "stop_g")] {
            let mut buf = expect.to_le_bytes().to_vec();
            buf.push(t);
            buf.extend(n.as_bytes());
            expect = crc32fast::hash(&buf);
        }
        assert_eq!(crc(one), expect);
        // The CRC depends on the names, the order and the flags.
        let two = [Entry {
            group: "g",
            name: "a",
            type_byte: 7 | CORE,
        }];
        assert_ne!(crc(one), crc(two));
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn item_layout() {
        assert_eq!(
            item_reply(5, 7, "pm", "vbat"),
            vec![2, 5, 0, 7, b'p', b'm', 0, b'v', b'b', b'a', b't', 0]
        );
    }
}
