//! The integer floor of a small non-negative `f32` in float arithmetic alone.
//!
//! Rust's `as` conversions saturate (NaN to 0, out of range to the bounds); on x86-64 that is a
//! scalar conversion with fixups, 12-14 instructions a value, and it keeps a loop from
//! vectorising. Adding `1.5 * 2^m` (`m` the mantissa width) rounds a float of magnitude below
//! `2^(m-1)` to the nearest integer and leaves that integer in the low mantissa bits; the floor
//! is that integer, or one less where it lies above the value. Exact for every value in the
//! stated range (tested against `as` there); any other value gives some integer, which the
//! callers only use after testing the range themselves.

/// `2^23 + 2^22`.
const ROUNDING_F32: f32 = 12_582_912.0;

/// `floor(x)` as a `u32` for `x` in `[0, 2^22)` (`x as u32` there).
#[inline(always)]
pub(crate) fn floor_f32(x: f32) -> u32 {
    let r = (x + ROUNDING_F32) - ROUNDING_F32;
    let f = if r > x { r - 1.0 } else { r };
    (f + ROUNDING_F32).to_bits() & 0x003f_ffff
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    /// Every `f32` in `[0, 2^22)` whose bits are a multiple of 7 (and all of `[0, 4096)` at
    /// every step of 1/64 and its neighbours): the truncation `as u32`.
    #[test]
    fn floor_f32_is_the_truncation() {
        let top = (4_194_304.0f32).to_bits();
        for bits in (0..top).step_by(7) {
            let x = f32::from_bits(bits);
            assert_eq!(floor_f32(x), x as u32, "x = {x:e}");
        }
        for k in 0..4096 * 64 {
            let x = k as f32 / 64.0;
            for y in [
                x,
                f32::from_bits(x.to_bits() + 1),
                f32::from_bits(x.to_bits().saturating_sub(1)),
            ] {
                assert_eq!(floor_f32(y), y as u32, "x = {y:e}");
            }
        }
    }
}
