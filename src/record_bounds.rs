//! The length prefixes of an MCAP record, checked against the record's own body before the
//! `mcap` crate parses it: the crate reserves what a string's or a map's length claims before
//! it reads a byte, so one damaged length (up to 4 GiB) in a 32-byte record is a 4 GiB
//! allocation, which aborts the process where memory is short (the recording reader's fuzz
//! target found it). Pure: an opcode and a body in, where the first length that does not fit
//! is out. Layouts from the MCAP specification (mcap.dev/spec), record by record.

/// Where a record's lengths go wrong: the field, what it claims, what is left.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Overrun {
    /// The field.
    pub field: &'static str,
    /// The length it claims, bytes.
    pub claims: u64,
    /// The bytes left in the record.
    pub left: usize,
}

impl std::fmt::Display for Overrun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "its {} claims {} bytes, {} are left in the record",
            self.field, self.claims, self.left
        )
    }
}

/// A cursor over one record's body.
struct Body<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Body<'a> {
    fn left(&self) -> usize {
        self.data.len() - self.at
    }

    fn take(&mut self, n: u64, field: &'static str) -> Result<&'a [u8], Overrun> {
        let left = self.left();
        if n > left as u64 {
            return Err(Overrun {
                field,
                claims: n,
                left,
            });
        }
        let n = n as usize;
        let s = &self.data[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    fn skip(&mut self, n: u64, field: &'static str) -> Result<(), Overrun> {
        self.take(n, field).map(|_| ())
    }

    fn u32(&mut self, field: &'static str) -> Result<u64, Overrun> {
        let b = self.take(4, field)?;
        Ok(u64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))
    }

    fn u64(&mut self, field: &'static str) -> Result<u64, Overrun> {
        let b = self.take(8, field)?;
        let mut a = [0; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    /// A string or a byte array with a 4-byte length.
    fn string(&mut self, field: &'static str) -> Result<(), Overrun> {
        let n = self.u32(field)?;
        self.skip(n, field)
    }

    /// A map of strings to strings: its byte length, then each key and value.
    fn string_map(&mut self, field: &'static str) -> Result<(), Overrun> {
        let n = self.u32(field)?;
        let inner = self.take(n, field)?;
        let mut m = Body { data: inner, at: 0 };
        while m.left() > 0 {
            m.string(field)?;
            m.string(field)?;
        }
        Ok(())
    }

    /// A map or an array of fixed-size entries: its byte length.
    fn fixed_map(&mut self, field: &'static str) -> Result<(), Overrun> {
        let n = self.u32(field)?;
        self.skip(n, field)
    }
}

/// The first length prefix of the body of a record of type `opcode` that claims more than the
/// body holds; None when every one fits (or the type has none).
pub fn overrun(opcode: u8, body: &[u8]) -> Option<Overrun> {
    let mut b = Body { data: body, at: 0 };
    let r = match opcode {
        // Header: profile, library.
        0x01 => b.string("profile").and_then(|_| b.string("library")),
        // Schema: id, name, encoding, data.
        0x03 => b
            .skip(2, "schema id")
            .and_then(|_| b.string("schema name"))
            .and_then(|_| b.string("schema encoding"))
            .and_then(|_| b.string("schema data")),
        // Channel: id, schema id, topic, message encoding, metadata.
        0x04 => b
            .skip(4, "channel ids")
            .and_then(|_| b.string("channel topic"))
            .and_then(|_| b.string("message encoding"))
            .and_then(|_| b.string_map("channel metadata")),
        // Chunk: start, end, uncompressed size, CRC, compression, records.
        0x06 => b
            .skip(28, "chunk header")
            .and_then(|_| b.string("chunk compression"))
            .and_then(|_| b.u64("chunk records"))
            .and_then(|n| b.skip(n, "chunk records")),
        // Message index: channel id, records.
        0x07 => b
            .skip(2, "channel id")
            .and_then(|_| b.fixed_map("message index records")),
        // Chunk index: start, end, offset, length, message index offsets, their length,
        // compression, sizes.
        0x08 => b
            .skip(32, "chunk index header")
            .and_then(|_| b.fixed_map("message index offsets"))
            .and_then(|_| b.skip(8, "message index length"))
            .and_then(|_| b.string("chunk index compression")),
        // Attachment: times, name, media type, data, CRC.
        0x09 => b
            .skip(16, "attachment times")
            .and_then(|_| b.string("attachment name"))
            .and_then(|_| b.string("attachment media type"))
            .and_then(|_| b.u64("attachment data"))
            .and_then(|n| b.skip(n, "attachment data"))
            .and_then(|_| b.skip(4, "attachment crc")),
        // Attachment index: offset, length, times, size, name, media type.
        0x0a => b
            .skip(40, "attachment index header")
            .and_then(|_| b.string("attachment index name"))
            .and_then(|_| b.string("attachment index media type")),
        // Statistics: counts, times, channel message counts.
        0x0b => b
            .skip(42, "statistics counts")
            .and_then(|_| b.fixed_map("channel message counts")),
        // Metadata: name, metadata.
        0x0c => b
            .string("metadata name")
            .and_then(|_| b.string_map("metadata")),
        // Metadata index: offset, length, name.
        0x0d => b
            .skip(16, "metadata index header")
            .and_then(|_| b.string("metadata index name")),
        _ => Ok(()),
    };
    r.err()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &[u8]) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s);
        v
    }

    #[test]
    fn a_header_whose_string_fits_passes_and_one_that_claims_gigabytes_does_not() {
        let good = [string(b"cfbridge"), string(b"mcap-rust")].concat();
        assert_eq!(overrun(0x01, &good), None);
        let mut bad = good.clone();
        bad[..4].copy_from_slice(&0xffff_ff08u32.to_le_bytes());
        let o = overrun(0x01, &bad).expect("an overrun");
        assert_eq!(o.field, "profile");
        assert_eq!(o.claims, 0xffff_ff08);
        assert_eq!(o.left, good.len() - 4);
        assert!(
            o.to_string().contains("profile claims 4294967048 bytes"),
            "{o}"
        );
    }

    #[test]
    fn a_channel_metadata_map_is_walked_entry_by_entry() {
        let map = [string(b"cfbridge_schema_version"), string(b"8")].concat();
        let mut body = vec![1, 0, 1, 0];
        body.extend(string(b"/law/tick"));
        body.extend(string(b"json"));
        body.extend(string(&map));
        assert_eq!(overrun(0x04, &body), None);
        // A value inside the map that claims more than the map holds.
        let len = body.len();
        body[len - 5..len - 1].copy_from_slice(&1000u32.to_le_bytes());
        assert_eq!(
            overrun(0x04, &body).map(|o| o.field),
            Some("channel metadata")
        );
    }

    #[test]
    fn short_or_empty_bodies_are_overruns_not_panics() {
        for op in 0u8..=0x10 {
            for n in 0..64 {
                let body = vec![0xff; n];
                let _ = overrun(op, &body);
            }
        }
        assert!(overrun(0x06, &[]).is_some());
        // Found by the fuzz target: an attachment with no room for its CRC made the mcap
        // crate slice backwards.
        let mut attachment = vec![0; 16];
        attachment.extend(string(b"a"));
        attachment.extend(string(b"b"));
        attachment.extend(0u64.to_le_bytes());
        assert_eq!(
            overrun(0x09, &attachment).map(|o| o.field),
            Some("attachment crc")
        );
        attachment.extend([0; 4]);
        assert_eq!(overrun(0x09, &attachment), None);
        assert!(mcap::parse_record(0x09, &attachment).is_ok());
        assert_eq!(overrun(0x05, &[]), None, "a message has no length prefix");
    }
}
