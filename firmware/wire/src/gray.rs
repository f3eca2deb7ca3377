//! The gray image's quantisation: the planner reads intensities in [0, 1], the wire
//! carries one byte per pixel. Both directions live here so the camera that sends and
//! the program that reads cannot drift apart.

/// The byte that carries intensity `v`: `v` clamped to [0, 1], scaled to 0..=255 and
/// rounded to nearest, halves away from zero (NaN sends 0).
pub fn quantise_gray(v: f32) -> u8 {
    libm::roundf(v.clamp(0.0, 1.0) * 255.0) as u8
}

/// The intensity in [0, 1] a byte carries: `g / 255`, so 0 is black and 255 white.
pub fn gray_to_unit(g: u8) -> f32 {
    f32::from(g) / 255.0
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    /// The expression the vehicle simulator quantised with before this crate owned it.
    fn reference(v: f32) -> u8 {
        (v.clamp(0.0, 1.0) * 255.0).round() as u8
    }

    #[test]
    fn every_byte_round_trips() {
        for g in 0..=255u8 {
            let v = gray_to_unit(g);
            assert!((0.0..=1.0).contains(&v));
            assert_eq!(quantise_gray(v), g, "byte {g}");
        }
        assert_eq!(gray_to_unit(0), 0.0);
        assert_eq!(gray_to_unit(255), 1.0);
    }

    #[test]
    fn clamps_and_rounds_half_away_from_zero() {
        assert_eq!(quantise_gray(-0.5), 0);
        assert_eq!(quantise_gray(-0.0), 0);
        assert_eq!(quantise_gray(2.0), 255);
        assert_eq!(quantise_gray(f32::INFINITY), 255);
        assert_eq!(quantise_gray(f32::NEG_INFINITY), 0);
        assert_eq!(quantise_gray(f32::NAN), 0);
        assert_eq!(quantise_gray(0.5), 128);
        assert_eq!(quantise_gray(0.5 / 255.0), 1);
    }

    #[test]
    fn matches_the_simulators_former_expression() {
        // Every rounding boundary k + 0.5 (k = 0..255) and its neighbours, bit by bit.
        for k in 0..=255u32 {
            let mid = (k as f32 + 0.5) / 255.0;
            let bits = mid.to_bits();
            for b in bits.saturating_sub(64)..=bits + 64 {
                let v = f32::from_bits(b);
                assert_eq!(quantise_gray(v), reference(v), "{v:e}");
            }
        }
        // A sweep of [0, 1] and beyond.
        let mut b = 0u32;
        while b < 0x4000_0000 {
            let v = f32::from_bits(b);
            assert_eq!(quantise_gray(v), reference(v), "{v:e}");
            assert_eq!(quantise_gray(-v), reference(-v), "{:e}", -v);
            b += 4099;
        }
    }
}
