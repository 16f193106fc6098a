//! The "smallest three" quaternion compression of full-state setpoints and packed poses:
//! bits 31-30 hold the index of the largest |component| (order x, y, z, w); the other three
//! follow in index order from bit 29 down, 10 bits each: a sign bit (set when the component's
//! sign differs from the largest's) and a 9-bit magnitude round(511 sqrt(2) |q|). The largest
//! is recovered as sqrt(1 - the others squared), with the largest taken positive.

/// Compresses a unit quaternion given as [x, y, z, w].
pub fn compress(q: [f32; 4]) -> u32 {
    let mut largest = 0;
    for i in 1..4 {
        if q[i].abs() > q[largest].abs() {
            largest = i;
        }
    }
    let negate = q[largest] < 0.0;
    let mut out = largest as u32;
    for (i, &c) in q.iter().enumerate() {
        if i == largest {
            continue;
        }
        let sign = u32::from((c < 0.0) != negate);
        let mag = ((c.abs() * std::f32::consts::SQRT_2 * 511.0) + 0.5).min(511.0) as u32;
        out = (out << 10) | (sign << 9) | mag;
    }
    out
}

/// Expands a compressed quaternion to [x, y, z, w] (unit length, largest component >= 0).
pub fn decompress(c: u32) -> [f32; 4] {
    let largest = (c >> 30) as usize;
    let mut q = [0.0f32; 4];
    let mut bits = c;
    let mut sum = 0.0;
    for i in (0..4).rev() {
        if i == largest {
            continue;
        }
        let mag = (bits & 0x1FF) as f32 / 511.0 / std::f32::consts::SQRT_2;
        let neg = bits & 0x200 != 0;
        bits >>= 10;
        q[i] = if neg { -mag } else { mag };
        sum += mag * mag;
    }
    q[largest] = (1.0 - sum).max(0.0).sqrt();
    q
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn identity_is_c0000000() {
        assert_eq!(compress([0.0, 0.0, 0.0, 1.0]), 0xC000_0000);
        assert_eq!(decompress(0xC000_0000), [0.0, 0.0, 0.0, 1.0]);
        // -q is the same rotation; the zero components carry flipped sign bits, as in the
        // firmware, and decode to (signed) zeros.
        assert_eq!(compress([0.0, 0.0, 0.0, -1.0]), 0xE008_0200);
        assert_eq!(decompress(0xE008_0200), [0.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn exact_bits_of_a_yaw_of_90_degrees() {
        // q = (0, 0, sin 45, cos 45): z and w tie, the first largest (z, index 2) wins.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let c = compress([0.0, 0.0, h, h]);
        assert_eq!(c >> 30, 2);
        // x = 0, y = 0, w = 511 (h * sqrt 2 * 511 = 511).
        assert_eq!(c & 0x3FFF_FFFF, 511);
    }

    proptest! {
        /// Round trip within the 9-bit resolution, as the same rotation.
        #[test]
        fn round_trip(v in prop::array::uniform4(-1.0f32..1.0)) {
            let n = (v.iter().map(|x| x * x).sum::<f32>()).sqrt();
            prop_assume!(n > 0.1);
            let q = v.map(|x| x / n);
            let r = decompress(compress(q));
            let dot: f32 = q.iter().zip(&r).map(|(a, b)| a * b).sum();
            prop_assert!(dot.abs() > 0.999, "{q:?} -> {r:?}");
        }

        /// Any 32-bit word decodes to a finite unit-ish quaternion, never a panic.
        #[test]
        fn any_word_decodes(c in any::<u32>()) {
            let q = decompress(c);
            prop_assert!(q.iter().all(|x| x.is_finite()));
        }
    }
}
