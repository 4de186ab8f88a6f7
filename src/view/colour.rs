//! Colour conversions between the class table (linear RGB) and what screens show (sRGB).

/// Linear → sRGB transfer function, one channel in [0, 1].
pub fn linear_to_srgb(c: f32) -> f32 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// A linear RGB class colour as 8-bit sRGB.
pub fn srgb8(linear: [f32; 3]) -> [u8; 3] {
    linear.map(|c| (linear_to_srgb(c) * 255.0).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transfer_function_matches_the_srgb_standard() {
        assert_eq!(linear_to_srgb(0.0), 0.0);
        assert!((linear_to_srgb(1.0) - 1.0).abs() < 1e-6);
        // 18 % grey is about 46 % in sRGB (IEC 61966-2-1).
        assert!((linear_to_srgb(0.18) - 0.4614).abs() < 1e-3);
        assert_eq!(srgb8([0.0, 0.5, 1.0]), [0, 188, 255]);
    }
}
