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
    /// The size of the field's entries, when it must hold a whole number of them (the mcap
    /// crate reads a last, partial one on into the fields after it).
    pub entry: Option<u64>,
}

impl std::fmt::Display for Overrun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.entry {
            Some(e) if !self.claims.is_multiple_of(e) => write!(
                f,
                "its {} claims {} bytes, not a whole number of {e}-byte entries",
                self.field, self.claims
            ),
            _ => write!(
                f,
                "its {} claims {} bytes, {} are left in the record",
                self.field, self.claims, self.left
            ),
        }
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
                entry: None,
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

    /// A map or an array of `entry`-byte entries: its byte length, a whole number of them.
    fn fixed_map(&mut self, field: &'static str, entry: u64) -> Result<(), Overrun> {
        let n = self.u32(field)?;
        if !n.is_multiple_of(entry) {
            return Err(Overrun {
                field,
                claims: n,
                left: self.left(),
                entry: Some(entry),
            });
        }
        self.skip(n, field)
    }
}

/// The records of an uncompressed chunk: each header's length within what is left, and each
/// record's own lengths within its body.
fn chunk_records(records: &[u8]) -> Result<(), Overrun> {
    let mut c = Body {
        data: records,
        at: 0,
    };
    while c.left() > 0 {
        let opcode = c.take(1, "chunk record opcode")?[0];
        let len = c.u64("chunk record length")?;
        let body = c.take(len, "chunk record")?;
        // A chunk holds no chunk (and is not walked into again: no recursion on crafted
        // nesting).
        if opcode == 0x06 {
            return Err(Overrun {
                field: "chunk record (a chunk inside a chunk)",
                claims: len,
                left: c.left(),
                entry: None,
            });
        }
        if let Some(o) = overrun(opcode, body) {
            return Err(o);
        }
    }
    Ok(())
}

/// Record types of an MCAP file's data section (before its data end record).
const DATA_RECORDS: [u8; 8] = [0x01, 0x03, 0x04, 0x05, 0x06, 0x07, 0x09, 0x0c];
/// Record types of its summary section.
pub const SUMMARY_RECORDS: [u8; 7] = [0x03, 0x04, 0x08, 0x0a, 0x0b, 0x0d, 0x0e];

/// A top-level record's header (an opcode and an 8-byte length).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Its record type.
    pub opcode: u8,
    /// Where its body starts.
    pub body_at: usize,
    /// Where its length says it ends (None: beyond any address).
    pub end: Option<usize>,
}

/// The header of the record at byte `at` of `bytes`, if all nine of its bytes are there.
pub fn header_at(bytes: &[u8], at: usize) -> Option<Header> {
    let head = bytes.get(at..at.checked_add(9)?)?;
    let mut len = [0; 8];
    len.copy_from_slice(&head[1..9]);
    let body_at = at + 9;
    let end = usize::try_from(u64::from_le_bytes(len))
        .ok()
        .and_then(|n| body_at.checked_add(n));
    Some(Header {
        opcode: head[0],
        body_at,
        end,
    })
}

/// The first damage among the top-level records of a whole MCAP file (`bytes`, magic
/// included), stepped through by their headers: where its record starts and what is wrong (a
/// length prefix that does not fit, a record type out of its section, a footer that is not
/// the last record). A record that runs past the end of the file stops the stepping without a
/// finding (the reader says what a file cut short is), unless it is a chunk without a CRC: the
/// mcap crate's reader streams the records of such a chunk as they come, trusting their
/// lengths, where it waits for a chunk with a CRC to be whole (cfbridge writes every CRC).
pub fn first_damage(bytes: &[u8]) -> Option<(usize, String)> {
    let mut at = 8;
    let mut past_data = false;
    while let Some(Header {
        opcode,
        body_at,
        end,
    }) = header_at(bytes, at)
    {
        let Some(end) = end.filter(|&end| end <= bytes.len()) else {
            let crc = bytes.get(body_at + 24..body_at + 28);
            return (opcode == 0x06 && crc == Some(&[0; 4][..]))
                .then(|| (at, "an unfinished chunk without a CRC".into()));
        };
        let body = &bytes[body_at..end];
        let damage = |what: String| Some((at, what));
        if opcode == 0x02 {
            // The footer: the last record, the closing magic after it.
            return (bytes.len() - end != 8)
                .then(|| (at, "a footer record before the file's end".into()));
        }
        if opcode == 0x0f {
            past_data = true;
        } else if past_data && !SUMMARY_RECORDS.contains(&opcode) {
            return damage(format!(
                "a record of type 0x{opcode:02x} in the summary section"
            ));
        } else if !past_data && !DATA_RECORDS.contains(&opcode) {
            return damage(format!(
                "a record of type 0x{opcode:02x} in the data section"
            ));
        }
        if let Some(o) = overrun(opcode, body) {
            return damage(format!("a record of type 0x{opcode:02x} is damaged: {o}"));
        }
        at = end;
    }
    None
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
        // Chunk: start, end, uncompressed size, CRC, compression, records; the records of an
        // uncompressed chunk each within what is left of it (the mcap crate's reader trusts
        // them and underflows a count).
        0x06 => b
            .skip(28, "chunk header")
            .and_then(|_| {
                let at = b.at;
                b.string("chunk compression")?;
                Ok(b.at - at == 4)
            })
            .and_then(|plain| {
                let n = b.u64("chunk records")?;
                let records = b.take(n, "chunk records")?;
                if plain {
                    chunk_records(records)
                } else {
                    Ok(())
                }
            }),
        // Message index: channel id, records.
        0x07 => b
            .skip(2, "channel id")
            .and_then(|_| b.fixed_map("message index records", 16)),
        // Chunk index: start, end, offset, length, message index offsets, their length,
        // compression, sizes.
        0x08 => b
            .skip(32, "chunk index header")
            .and_then(|_| b.fixed_map("message index offsets", 10))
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
            .and_then(|_| b.fixed_map("channel message counts", 10)),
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
    fn a_map_of_fixed_entries_holds_a_whole_number_of_them() {
        // Found by the fuzz target: a chunk index whose offsets map claims 7 bytes; the mcap
        // crate reads a 10-byte entry, on into the compression string's length.
        let mut body = vec![0; 32];
        body.extend(7u32.to_le_bytes());
        body.extend([0; 7 + 8]);
        body.extend(string(b"zstd"));
        body.extend([0; 16]);
        let o = overrun(0x08, &body).expect("an overrun");
        assert_eq!(
            (o.field, o.claims, o.entry),
            ("message index offsets", 7, Some(10))
        );
        assert!(
            o.to_string()
                .contains("not a whole number of 10-byte entries"),
            "{o}"
        );
        let mut good = vec![0; 32];
        good.extend(10u32.to_le_bytes());
        good.extend([0; 10 + 8]);
        good.extend(string(b"zstd"));
        good.extend([0; 16]);
        assert_eq!(overrun(0x08, &good), None);
        assert!(mcap::parse_record(0x08, &good).is_ok());
    }

    #[test]
    fn the_records_of_an_uncompressed_chunk_fit_in_it() {
        let chunk = |records: &[u8]| {
            let mut body = vec![0; 28];
            body.extend(string(b""));
            body.extend((records.len() as u64).to_le_bytes());
            body.extend_from_slice(records);
            body
        };
        let mut message = vec![0x05];
        message.extend(22u64.to_le_bytes());
        message.extend([0; 22]);
        assert_eq!(overrun(0x06, &chunk(&message)), None);
        // Found by the fuzz target: a record inside that claims more than the chunk has left.
        let mut long = vec![0x05];
        long.extend(4000u64.to_le_bytes());
        long.extend([0; 22]);
        let o = overrun(0x06, &chunk(&long)).expect("an overrun");
        assert_eq!((o.field, o.claims), ("chunk record", 4000));
        // A compressed chunk's records are the decompressor's to check.
        let mut zstd = vec![0; 28];
        zstd.extend(string(b"zstd"));
        zstd.extend(4u64.to_le_bytes());
        zstd.extend([0xff; 4]);
        assert_eq!(overrun(0x06, &zstd), None);
    }

    #[test]
    fn a_file_is_stepped_through_record_by_record() {
        let record = |op: u8, body: &[u8]| {
            let mut v = vec![op];
            v.extend((body.len() as u64).to_le_bytes());
            v.extend_from_slice(body);
            v
        };
        let header = record(0x01, &[string(b"cfbridge"), string(b"mcap-rust")].concat());
        let data_end = record(0x0f, &[0; 4]);
        let footer = record(0x02, &[0; 20]);
        let file = |parts: &[&[u8]]| {
            let mut v = b"\x89MCAP0\r\n".to_vec();
            for p in parts {
                v.extend_from_slice(p);
            }
            v.extend_from_slice(b"\x89MCAP0\r\n");
            v
        };
        assert_eq!(first_damage(&file(&[&header, &data_end, &footer])), None);
        // A footer in the middle (a flipped opcode): the rest of the file is not dropped unsaid.
        let early = file(&[&header, &footer, &data_end, &footer]);
        let (at, why) = first_damage(&early).expect("damage");
        assert_eq!(at, 8 + header.len());
        assert!(why.contains("footer record before the file's end"), "{why}");
        // A summary-only record in the data section.
        let offset = record(0x0e, &[0; 17]);
        let (_, why) =
            first_damage(&file(&[&header, &offset, &data_end, &footer])).expect("damage");
        assert!(why.contains("0x0e in the data section"), "{why}");
        // A chunk nested in an uncompressed chunk.
        let mut chunk = vec![0; 28];
        chunk.extend(string(b""));
        let inner = record(0x06, &[0; 40]);
        chunk.extend((inner.len() as u64).to_le_bytes());
        chunk.extend(inner);
        let (_, why) = first_damage(&file(&[&header, &record(0x06, &chunk), &data_end, &footer]))
            .expect("damage");
        assert!(why.contains("a chunk inside a chunk"), "{why}");
        // Cut short: no finding here.
        let cut = file(&[&header, &data_end, &footer]);
        assert_eq!(first_damage(&cut[..cut.len() - 20]), None);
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
