//! Seeded, stateless noise: lattice value noise for relief and albedo, and counter-based random
//! numbers for sensor noise. Stateless means a pixel's value depends only on (seed, position), so
//! rendering in parallel gives the same bytes as rendering in order.

/// A 64-bit mix (SplitMix64's finaliser): consecutive inputs give unrelated outputs.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform number in [0, 1) from a key.
pub fn unit_from_key(key: u64) -> f64 {
    (mix64(key) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal number from a key (Box–Muller on two derived uniforms).
pub fn normal_from_key(key: u64) -> f64 {
    let u1 = unit_from_key(key).max(1e-300);
    let u2 = unit_from_key(key ^ 0xD6E8_FEB8_6659_FD93);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn lattice(seed: u64, i: i64, j: i64) -> f64 {
    let key = seed
        ^ (i as u64).wrapping_mul(0x8CB9_2BA7_2F3D_8DD7)
        ^ (j as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    2.0 * unit_from_key(key) - 1.0
}

/// (sin, cos) of 0.5·k + 0.3: each octave is rotated a little so lattice rows do not line up.
const OCTAVE_ROTATION: [(f64, f64); MAX_OCTAVES] = [
    (0.295520206661339, 0.955336489125605),
    (0.717356090899522, 0.696706709347165),
    (0.963558185417192, 0.267498828624587),
    (0.973847630878195, -0.227202094693087),
    (0.745705212176720, -0.666276021279824),
    (0.334988150155905, -0.942222340668658),
    (-0.157745694143248, -0.987479769908864),
    (-0.611857890942718, -0.790967711914416),
    (-0.916165936749454, -0.400799172079975),
    (-0.996164608835840, 0.087498983439446),
    (-0.832267442223901, 0.554374336179160),
    (-0.464602179413757, 0.885519516941318),
    (0.016813900484349, 0.999858636383415),
    (0.494113351138608, 0.869397490349825),
    (0.850436620628564, 0.526077517381105),
    (0.998543345374604, 0.053955420562649),
    (0.902171833756293, -0.431376844970620),
    (0.584917192891761, -0.811093014061656),
    (0.124454423507061, -0.992225325452603),
    (-0.366479129251928, -0.930426272104753),
    (-0.767685809763582, -0.640826417594993),
    (-0.980936230066491, -0.194329906455334),
    (-0.954019249902088, 0.299745343277014),
    (-0.693525084777122, 0.720432478990838),
];

/// Most octaves a fractal sums.
const MAX_OCTAVES: usize = 24;

/// `x.floor()` without a libm call (values well inside the i64 range).
#[inline]
pub fn fast_floor(x: f64) -> f64 {
    let i = x as i64 as f64;
    if i > x { i - 1.0 } else { i }
}

fn quintic(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Value noise in [−1, 1] with unit lattice spacing, C2-smooth.
pub fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (fx, fy) = (fast_floor(x), fast_floor(y));
    let (i, j) = (fx as i64, fy as i64);
    let (u, v) = (quintic(x - fx), quintic(y - fy));
    let a = lattice(seed, i, j);
    let b = lattice(seed, i + 1, j);
    let c = lattice(seed, i, j + 1);
    let d = lattice(seed, i + 1, j + 1);
    let top = a + (b - a) * u;
    let bottom = c + (d - c) * u;
    top + (bottom - top) * v
}

/// Fractal (fBm) value noise: octaves of wavelength `longest`, `longest/2`, ... down to
/// `shortest`, amplitude multiplied by `persistence` per octave, with octaves shorter than
/// `2 · footprint` faded out (a band limit, so a distant surface does not alias). Normalised so
/// the sum of amplitudes is 1.
pub fn fractal(
    seed: u64,
    x: f64,
    y: f64,
    longest: f64,
    shortest: f64,
    persistence: f64,
    footprint: f64,
) -> f64 {
    let mut sum = 0.0;
    let mut norm = 0.0;
    let mut wavelength = longest;
    let mut amplitude = 1.0;
    let mut octave = 0usize;
    while wavelength >= shortest && octave < MAX_OCTAVES {
        // Full weight when the wavelength is 4 footprints or more, none below 2.
        let fade = ((wavelength / footprint.max(1e-12) - 2.0) / 2.0).clamp(0.0, 1.0);
        norm += amplitude;
        if fade > 0.0 {
            let (s, c) = OCTAVE_ROTATION[octave];
            let (rx, ry) = (c * x - s * y, s * x + c * y);
            let inv = 1.0 / wavelength;
            sum += amplitude
                * fade
                * value_noise(
                    seed.wrapping_add((octave as u64).wrapping_mul(0x51_7CC1)),
                    rx * inv,
                    ry * inv,
                );
        }
        wavelength *= 0.5;
        amplitude *= persistence;
        octave += 1;
    }
    if norm > 0.0 { sum / norm } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_numbers_have_unit_variance() {
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|k| normal_from_key(k as u64 * 7919)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.04, "{var}");
    }

    #[test]
    fn value_noise_is_continuous_and_bounded() {
        for k in 0..1000 {
            let x = k as f64 * 0.0137;
            let a = value_noise(3, x, 0.5 * x);
            let b = value_noise(3, x + 1e-6, 0.5 * x);
            assert!(a.abs() <= 1.0 && (a - b).abs() < 1e-4);
        }
    }
}
