//! Philox4x32-10 and the integer-only Box-Muller transform: the CPU twin of `wgsl/philox.wgsl`.
//!
//! Why integer arithmetic: GPU transcendentals (`log`, `cos`) differ from libm by a few ulps and
//! drivers may fuse multiply-adds, so a float Box-Muller cannot be bit-identical across devices.
//! Here `-log2 u` (squaring method), `sqrt` (digit by digit) and `cos`/`sin` (CORDIC) are exact
//! integer algorithms; the only float operations are conversions of integers truncated to 24
//! significant bits (exact) and one multiply (correctly rounded in WGSL and IEEE-754 alike).
//!
//! Tolerance: bit-identical to the WGSL for every input. Against f64 Box-Muller on the same
//! words the normals agree to 2e-6 absolute (documented and tested in `tests`).
//!
//! Hand-written rather than taken from a crate because the CPU side has to mirror the WGSL
//! operation for operation; the `rand` family's Philox does not expose the integer pipeline.

/// Philox multipliers and Weyl key increments (Random123).
pub const PHILOX_M0: u32 = 0xD251_1F53;
pub const PHILOX_M1: u32 = 0xCD9E_8D57;
pub const PHILOX_W0: u32 = 0x9E37_79B9;
pub const PHILOX_W1: u32 = 0xBB67_AE85;

/// atan(2^-i) in binary-angle units (2^32 = one turn), i = 0..29; the WGSL holds the same table.
pub const CORDIC_ATAN: [i32; 30] = [
    536870912, 316933406, 167458907, 85004756, 42667331, 21354465, 10679838, 5340245, 2670163, 1335087, 667544, 333772,
    166886, 83443, 41722, 20861, 10430, 5215, 2608, 1304, 652, 326, 163, 81, 41, 20, 10, 5, 3, 1,
];
/// CORDIC gain prod 1/sqrt(1 + 2^-2i), Q1.30.
pub const CORDIC_K_Q30: i32 = 652032874;
/// 2 ln 2, Q2.30.
pub const TWO_LN2_Q30: u32 = 1488522236;
const TWO_POW_M24: f32 = 5.960_464_5e-8;
const TWO_POW_M59: f32 = 1.734_723_5e-18;

/// The Philox key of a 64-bit seed.
pub fn key(seed: u64) -> [u32; 2] {
    [seed as u32, (seed >> 32) as u32]
}

/// 64-bit counter as the (lo, hi) pair the WGSL takes.
pub fn counter_words(counter: u64) -> [u32; 2] {
    [counter as u32, (counter >> 32) as u32]
}

#[inline]
pub fn mul_wide(a: u32, b: u32) -> (u32, u32) {
    let p = u64::from(a) * u64::from(b);
    ((p >> 32) as u32, p as u32)
}

pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let mut c = counter;
    let mut k = key;
    for _ in 0..10 {
        let (hi0, lo0) = mul_wide(PHILOX_M0, c[0]);
        let (hi1, lo1) = mul_wide(PHILOX_M1, c[2]);
        c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0];
        k = [k[0].wrapping_add(PHILOX_W0), k[1].wrapping_add(PHILOX_W1)];
    }
    c
}

/// Four random words: draw `index` of the sequence addressed by (seed, stream, counter).
/// Kernels address draws as (seed = run, stream = particle or item, counter = step).
#[inline]
pub fn draw(key: [u32; 2], stream: u32, counter: [u32; 2], index: u32) -> [u32; 4] {
    philox4x32_10([index, counter[0], counter[1], stream], key)
}

/// Uniform on (0, 1): odd multiples of 2^-24, exact in f32, never 0 or 1.
#[inline]
pub fn uniform_from_bits(x: u32) -> f32 {
    ((x >> 8) | 1) as f32 * TWO_POW_M24
}

/// -log2((a | 1) / 2^32) in Q6.26 by the squaring method.
pub fn neg_log2_q26(a: u32) -> u32 {
    let x = a | 1;
    let lz = x.leading_zeros();
    let mut m = x << lz;
    let mut f = 0u32;
    for _ in 0..26 {
        let (hi, lo) = mul_wide(m, m);
        f <<= 1;
        if hi >> 31 != 0 {
            f |= 1;
            m = hi;
        } else {
            m = (hi << 1) | (lo >> 31);
        }
    }
    ((1 + lz) << 26) - f
}

/// floor(sqrt(hi * 2^32)), digit by digit.
pub fn isqrt_hi(hi: u32) -> u32 {
    let n = u64::from(hi) << 32;
    let mut rem = 0u64;
    let mut root = 0u64;
    for i in (0..32).rev() {
        rem = (rem << 2) | ((n >> (2 * i)) & 3);
        root <<= 1;
        let trial = (root << 1) | 1;
        if rem >= trial {
            rem -= trial;
            root |= 1;
        }
    }
    root as u32
}

/// (cos, sin) of 2 pi b / 2^32 in Q1.30 by CORDIC.
pub fn cordic_cos_sin(b: u32) -> (i32, i32) {
    let quadrant = b >> 30;
    let mut z = (b & 0x3FFF_FFFF) as i32;
    let mut x = CORDIC_K_Q30;
    let mut y = 0i32;
    for (i, &atan) in CORDIC_ATAN.iter().enumerate() {
        let (dx, dy) = (y >> i, x >> i);
        if z >= 0 {
            x -= dx;
            y += dy;
            z -= atan;
        } else {
            x += dx;
            y -= dy;
            z += atan;
        }
    }
    match quadrant {
        0 => (x, y),
        1 => (-y, x),
        2 => (-x, -y),
        _ => (y, -x),
    }
}

/// x truncated to its 24 leading significant bits, so the conversion to f32 is exact.
#[inline]
pub fn exact_f32(x: u32) -> f32 {
    let lz = x.leading_zeros();
    let keep = if lz < 8 { x & !((1u32 << (8 - lz)) - 1) } else { x };
    keep as f32
}

#[inline]
fn fixed_product(r: u32, c: i32) -> f32 {
    let v = exact_f32(r) * exact_f32(c.unsigned_abs()) * TWO_POW_M59;
    if c < 0 { -v } else { v }
}

/// Two independent standard normals from two random words.
pub fn box_muller(a: u32, b: u32) -> [f32; 2] {
    let l = neg_log2_q26(a);
    let (hi, lo) = mul_wide(l, TWO_LN2_Q30);
    let r2 = (hi << 2) | (lo >> 30);
    let r = isqrt_hi(r2);
    let (c, s) = cordic_cos_sin(b);
    [fixed_product(r, c), fixed_product(r, s)]
}

/// A seeded sequence of Philox words for host code and tests that want "the next number"
/// rather than counter-addressed draws (test inputs, a registration's random pairs, synthetic
/// benchmark data): block `n` is `draw(key(seed), 0, n, 0)`. The project's one RNG, so no
/// SplitMix or other generator is written beside it.
#[derive(Clone, Debug)]
pub struct Sequence {
    key: [u32; 2],
    block: u64,
    words: [u32; 4],
    used: usize,
}

impl Sequence {
    pub fn new(seed: u64) -> Sequence {
        Sequence { key: key(seed), block: 0, words: [0; 4], used: 4 }
    }

    pub fn next_u32(&mut self) -> u32 {
        if self.used == 4 {
            self.words = draw(self.key, 0, counter_words(self.block), 0);
            self.block += 1;
            self.used = 0;
        }
        self.used += 1;
        self.words[self.used - 1]
    }

    pub fn next_u64(&mut self) -> u64 {
        (u64::from(self.next_u32()) << 32) | u64::from(self.next_u32())
    }

    /// Uniform on (0, 1) with 53 random bits, never 0 or 1.
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Uniform on [0, n) (by a 128-bit multiply; the bias is below 2^-64 * n), 0 when n is 0.
    pub fn below(&mut self, n: u64) -> u64 {
        ((u128::from(self.next_u64()) * u128::from(n)) >> 64) as u64
    }

    /// Uniform on (lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// A uniformly random permutation of `v` (Fisher-Yates).
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            v.swap(i, self.below(i as u64 + 1) as usize);
        }
    }

    /// A standard normal (f64 Box-Muller; not the bit-exact integer pipeline the kernels use).
    pub fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Known-answer vectors from Random123's `kat_vectors` for philox4x32_10.
    #[test]
    fn philox_known_answers() {
        assert_eq!(philox4x32_10([0; 4], [0; 2]), [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8]);
        assert_eq!(philox4x32_10([u32::MAX; 4], [u32::MAX; 2]), [0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd]);
        assert_eq!(
            philox4x32_10([0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344], [0xa4093822, 0x299f31d0]),
            [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1]
        );
    }

    #[test]
    fn constants_match_their_definitions() {
        for (i, &t) in CORDIC_ATAN.iter().enumerate() {
            let exact = (0.5f64.powi(i as i32)).atan() / std::f64::consts::TAU * 2f64.powi(32);
            assert_eq!(t, exact.round() as i32, "CORDIC_ATAN[{i}]");
        }
        let k: f64 = (0..30).map(|i| 1.0 / (1.0 + 0.25f64.powi(i)).sqrt()).product();
        assert_eq!(CORDIC_K_Q30, (k * 2f64.powi(30)).round() as i32);
        assert_eq!(TWO_LN2_Q30, (2.0 * std::f64::consts::LN_2 * 2f64.powi(30)).round() as u32);
        assert_eq!(TWO_POW_M24, 2f32.powi(-24));
        assert_eq!(TWO_POW_M59, 2f32.powi(-59));
    }

    #[test]
    fn fixed_point_pieces_match_f64() {
        let mut worst = [0f64; 3];
        for i in 0..20_000u32 {
            let a = philox4x32_10([i, 0, 0, 0], [7, 9]);
            let u = f64::from(a[0] | 1) / 2f64.powi(32);
            let l = f64::from(neg_log2_q26(a[0])) / 2f64.powi(26);
            worst[0] = worst[0].max((l + u.log2()).abs());
            let r = f64::from(isqrt_hi(a[1])) / 2f64.powi(16);
            worst[1] = worst[1].max((r - f64::from(a[1]).sqrt()).abs());
            let (c, s) = cordic_cos_sin(a[2]);
            let th = f64::from(a[2]) / 2f64.powi(32) * std::f64::consts::TAU;
            let e = (f64::from(c) / 2f64.powi(30) - th.cos()).abs();
            worst[2] = worst[2].max(e.max((f64::from(s) / 2f64.powi(30) - th.sin()).abs()));
        }
        assert!(worst[0] < 2e-7, "log2 error {}", worst[0]);
        // floor(sqrt(a) 2^16): never more than one unit of 2^-16 low.
        assert!(worst[1] <= 2f64.powi(-16), "sqrt error {}", worst[1]);
        assert!(worst[2] < 5e-8, "cordic error {}", worst[2]);
    }

    #[test]
    fn box_muller_matches_f64_transform() {
        let mut worst = 0f64;
        for i in 0..50_000u32 {
            let w = philox4x32_10([i, 1, 2, 3], [11, 13]);
            let z = box_muller(w[0], w[1]);
            let u1 = f64::from(w[0] | 1) / 2f64.powi(32);
            let th = f64::from(w[1]) / 2f64.powi(32) * std::f64::consts::TAU;
            let r = (-2.0 * u1.ln()).sqrt();
            worst = worst.max((f64::from(z[0]) - r * th.cos()).abs());
            worst = worst.max((f64::from(z[1]) - r * th.sin()).abs());
        }
        assert!(worst < 2e-6, "box-muller error {worst}");
    }

    #[test]
    fn uniforms_stay_inside_the_open_interval() {
        assert!(uniform_from_bits(0) > 0.0);
        assert!(uniform_from_bits(u32::MAX) < 1.0);
        assert_eq!(uniform_from_bits(u32::MAX), 1.0 - 2f32.powi(-24));
    }

    #[test]
    fn a_sequence_is_its_seed_s_philox_blocks_in_order() {
        let mut a = Sequence::new(7);
        let words: Vec<u32> = (0..8).map(|_| a.next_u32()).collect();
        let b0 = draw(key(7), 0, counter_words(0), 0);
        let b1 = draw(key(7), 0, counter_words(1), 0);
        assert_eq!(words, [b0, b1].concat());
        let mut s = Sequence::new(3);
        let u: Vec<f64> = (0..10_000).map(|_| s.uniform()).collect();
        assert!(u.iter().all(|&x| x > 0.0 && x < 1.0));
        let mean = u.iter().sum::<f64>() / u.len() as f64;
        assert!((mean - 0.5).abs() < 0.01, "{mean}");
        let n: Vec<f64> = (0..10_000).map(|_| s.normal()).collect();
        let var = n.iter().map(|x| x * x).sum::<f64>() / n.len() as f64;
        assert!((var - 1.0).abs() < 0.05, "{var}");
        assert!((0..1000).all(|_| s.below(7) < 7));
        assert_eq!(s.below(0), 0);
    }
}
