//! Typed values of log variables and parameters, with their CRTP type codes and encodings.

/// A value in one of the firmware's scalar types.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// uint8.
    U8(u8),
    /// uint16.
    U16(u16),
    /// uint32.
    U32(u32),
    /// int8.
    I8(i8),
    /// int16.
    I16(i16),
    /// int32.
    I32(i32),
    /// float.
    F32(f32),
}

/// A scalar type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// uint8.
    U8,
    /// uint16.
    U16,
    /// uint32.
    U32,
    /// int8.
    I8,
    /// int16.
    I16,
    /// int32.
    I32,
    /// float.
    F32,
    /// IEEE half float (log transmission only).
    F16,
}

impl Kind {
    /// The log TOC type code (1..=8).
    pub fn log_code(self) -> u8 {
        match self {
            Kind::U8 => 1,
            Kind::U16 => 2,
            Kind::U32 => 3,
            Kind::I8 => 4,
            Kind::I16 => 5,
            Kind::I32 => 6,
            Kind::F32 => 7,
            Kind::F16 => 8,
        }
    }

    /// The type for a log type code, if valid.
    pub fn from_log_code(code: u8) -> Option<Kind> {
        Some(match code {
            1 => Kind::U8,
            2 => Kind::U16,
            3 => Kind::U32,
            4 => Kind::I8,
            5 => Kind::I16,
            6 => Kind::I32,
            7 => Kind::F32,
            8 => Kind::F16,
            _ => return None,
        })
    }

    /// The param TOC type byte without flags.
    pub fn param_code(self) -> u8 {
        match self {
            Kind::I8 => 0x00,
            Kind::I16 => 0x01,
            Kind::I32 => 0x02,
            Kind::F16 => 0x05,
            Kind::F32 => 0x06,
            Kind::U8 => 0x08,
            Kind::U16 => 0x09,
            Kind::U32 => 0x0A,
        }
    }

    /// Bytes on the wire.
    pub fn width(self) -> usize {
        match self {
            Kind::U8 | Kind::I8 => 1,
            Kind::U16 | Kind::I16 | Kind::F16 => 2,
            Kind::U32 | Kind::I32 | Kind::F32 => 4,
        }
    }
}

/// f32 to IEEE half (round to nearest even, overflow to infinity).
pub fn f16_bits(x: f32) -> u16 {
    let b = x.to_bits();
    let sign = ((b >> 16) & 0x8000) as u16;
    let exp = ((b >> 23) & 0xFF) as i32;
    let man = b & 0x7F_FFFF;
    if exp == 0xFF {
        return sign | 0x7C00 | if man != 0 { 0x200 } else { 0 };
    }
    let e = exp - 127 + 15;
    if e >= 0x1F {
        return sign | 0x7C00;
    }
    if e <= 0 {
        if e < -10 {
            return sign;
        }
        let m = (man | 0x80_0000) >> (1 - e);
        let round = (m >> 12) & 1 != 0 && (m & 0x1FFF) != 0x1000 || (m >> 12) & 3 == 3;
        return sign | ((m >> 13) as u16 + u16::from(round));
    }
    let half = sign | ((e as u16) << 10) | (man >> 13) as u16;
    let rest = man & 0x1FFF;
    if rest > 0x1000 || (rest == 0x1000 && half & 1 == 1) {
        half + 1
    } else {
        half
    }
}

impl Value {
    /// The type.
    pub fn kind(&self) -> Kind {
        match self {
            Value::U8(_) => Kind::U8,
            Value::U16(_) => Kind::U16,
            Value::U32(_) => Kind::U32,
            Value::I8(_) => Kind::I8,
            Value::I16(_) => Kind::I16,
            Value::I32(_) => Kind::I32,
            Value::F32(_) => Kind::F32,
        }
    }

    /// As a float.
    pub fn as_f64(&self) -> f64 {
        match *self {
            Value::U8(v) => v as f64,
            Value::U16(v) => v as f64,
            Value::U32(v) => v as f64,
            Value::I8(v) => v as f64,
            Value::I16(v) => v as f64,
            Value::I32(v) => v as f64,
            Value::F32(v) => v as f64,
        }
    }

    /// `x` converted to `kind` as C does (floats truncate toward zero, integers wrap through
    /// the widest type; the simulator's values stay in range).
    pub fn from_f64(kind: Kind, x: f64) -> Value {
        let i = if x.is_finite() { x.trunc() as i64 } else { 0 };
        match kind {
            Kind::U8 => Value::U8(i as u8),
            Kind::U16 => Value::U16(i as u16),
            Kind::U32 => Value::U32(i as u32),
            Kind::I8 => Value::I8(i as i8),
            Kind::I16 => Value::I16(i as i16),
            Kind::I32 => Value::I32(i as i32),
            Kind::F32 | Kind::F16 => Value::F32(x as f32),
        }
    }

    /// Little-endian bytes in `kind` (converting as the log subsystem does).
    pub fn encode_as(&self, kind: Kind, out: &mut Vec<u8>) {
        match (kind, Value::from_f64(kind, self.as_f64())) {
            (Kind::F16, _) => out.extend(f16_bits(self.as_f64() as f32).to_le_bytes()),
            (_, Value::U8(v)) => out.push(v),
            (_, Value::I8(v)) => out.push(v as u8),
            (_, Value::U16(v)) => out.extend(v.to_le_bytes()),
            (_, Value::I16(v)) => out.extend(v.to_le_bytes()),
            (_, Value::U32(v)) => out.extend(v.to_le_bytes()),
            (_, Value::I32(v)) => out.extend(v.to_le_bytes()),
            (_, Value::F32(v)) => out.extend(v.to_le_bytes()),
        }
    }

    /// Own little-endian bytes.
    pub fn encode(&self, out: &mut Vec<u8>) {
        self.encode_as(self.kind(), out)
    }

    /// Reads a value of `kind` from the first bytes of `b`.
    pub fn decode(kind: Kind, b: &[u8]) -> Option<Value> {
        let b = b.get(..kind.width())?;
        Some(match kind {
            Kind::U8 => Value::U8(b[0]),
            Kind::I8 => Value::I8(b[0] as i8),
            Kind::U16 => Value::U16(u16::from_le_bytes([b[0], b[1]])),
            Kind::I16 => Value::I16(i16::from_le_bytes([b[0], b[1]])),
            Kind::U32 => Value::U32(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Kind::I32 => Value::I32(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Kind::F32 => Value::F32(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Kind::F16 => return None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_floats() {
        assert_eq!(f16_bits(1.0), 0x3C00);
        assert_eq!(f16_bits(-2.0), 0xC000);
        assert_eq!(f16_bits(0.5), 0x3800);
        assert_eq!(f16_bits(65504.0), 0x7BFF);
        assert_eq!(f16_bits(1e6), 0x7C00);
        assert_eq!(f16_bits(0.0), 0);
    }

    #[test]
    fn encodings() {
        let mut b = Vec::new();
        Value::F32(1.5).encode_as(Kind::I16, &mut b);
        assert_eq!(b, 1i16.to_le_bytes());
        b.clear();
        Value::U16(513).encode(&mut b);
        assert_eq!(b, vec![1, 2]);
        assert_eq!(
            Value::decode(Kind::F32, &1.0f32.to_le_bytes()),
            Some(Value::F32(1.0))
        );
        assert_eq!(Value::decode(Kind::U32, &[1, 2]), None);
    }
}
