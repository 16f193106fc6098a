//! Reading little-endian fields from a payload without panicking.

use super::CrtpError;

/// A cursor over a payload; every read checks the length.
#[derive(Debug, Clone, Copy)]
pub struct Reader<'a> {
    what: &'static str,
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    /// Reads `bytes`, naming `what` in errors.
    pub fn new(what: &'static str, bytes: &'a [u8]) -> Self {
        Reader { what, bytes, at: 0 }
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], CrtpError> {
        let end = self.at + N;
        let slice = self.bytes.get(self.at..end).ok_or(CrtpError::Short {
            what: self.what,
            need: end,
            got: self.bytes.len(),
        })?;
        self.at = end;
        let mut out = [0; N];
        out.copy_from_slice(slice);
        Ok(out)
    }

    /// Fails unless at least `n` bytes remain.
    pub fn need(&self, n: usize) -> Result<(), CrtpError> {
        if self.bytes.len() < self.at + n {
            Err(CrtpError::Short {
                what: self.what,
                need: self.at + n,
                got: self.bytes.len(),
            })
        } else {
            Ok(())
        }
    }

    /// Bytes not read yet.
    pub fn rest(&self) -> &'a [u8] {
        &self.bytes[self.at.min(self.bytes.len())..]
    }

    /// One byte.
    pub fn u8(&mut self) -> Result<u8, CrtpError> {
        Ok(self.take::<1>()?[0])
    }

    /// Little-endian u16.
    pub fn u16(&mut self) -> Result<u16, CrtpError> {
        Ok(u16::from_le_bytes(self.take()?))
    }

    /// Little-endian i16.
    pub fn i16(&mut self) -> Result<i16, CrtpError> {
        Ok(i16::from_le_bytes(self.take()?))
    }

    /// Little-endian u32.
    pub fn u32(&mut self) -> Result<u32, CrtpError> {
        Ok(u32::from_le_bytes(self.take()?))
    }

    /// Little-endian f32.
    pub fn f32(&mut self) -> Result<f32, CrtpError> {
        Ok(f32::from_le_bytes(self.take()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_and_refuses_short_input() {
        let mut r = Reader::new("x", &[1, 2, 0, 0, 0x80, 0x3f]);
        assert_eq!(r.u16().unwrap(), 0x0201);
        assert_eq!(r.f32().unwrap(), 1.0);
        assert_eq!(
            r.u8(),
            Err(CrtpError::Short {
                what: "x",
                need: 7,
                got: 6
            })
        );
    }
}
