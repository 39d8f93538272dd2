//! Deterministic randomness for the hard generator: a seeded generator of
//! uniform and normal deviates, counter-based hashes (the value at pixel `i`
//! does not depend on the order pixels are visited, so renders are the same
//! for every thread count) and 3-D gradient noise with its fractal sum, for
//! clouds and lamp colours fixed to the ground.

use glam::DVec3;

use crate::testing::splitmix64;

/// A seeded stream of random numbers (splitmix64).
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (splitmix64(&mut self.0) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in [lo, hi] (inclusive).
    pub fn int(&mut self, lo: u64, hi: u64) -> u64 {
        if hi <= lo {
            return lo;
        }
        lo + (self.uniform() * (hi - lo + 1) as f64)
            .floor()
            .min((hi - lo) as f64) as u64
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// A standard normal deviate (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// A fresh seed derived from this stream (for an independent sub-stream).
    pub fn fork(&mut self) -> u64 {
        splitmix64(&mut self.0)
    }
}

/// A 64-bit hash of two words (splitmix64's finaliser on a combination):
/// the counter-based generator behind per-pixel noise.
#[inline]
pub fn hash2(a: u64, b: u64) -> u64 {
    let mut s = a ^ b.wrapping_mul(0xD6E8_FEB8_6659_FD93).rotate_left(17);
    splitmix64(&mut s)
}

/// Uniform in [0, 1) from a hash of (`seed`, `i`).
#[inline]
pub fn unit_at(seed: u64, i: u64) -> f64 {
    (hash2(seed, i) >> 11) as f64 / (1u64 << 53) as f64
}

/// An approximately standard normal deviate from one hash of (`seed`,
/// `i`): the sum of its four 16-bit uniforms, centred and scaled (Irwin–Hall
/// with n = 4: unit variance, tails cut at ±3.5σ), cheap enough for
/// per-pixel sensor noise.
#[inline]
pub fn normal_at(seed: u64, i: u64) -> f32 {
    let h = hash2(seed, i);
    let s = (h & 0xFFFF) + ((h >> 16) & 0xFFFF) + ((h >> 32) & 0xFFFF) + (h >> 48);
    (s as f32 * (1.0 / 65_536.0) - 2.0) * 1.732_050_8
}

/// The twelve edge directions of a cube: the gradients of the lattice.
const GRADIENTS: [[f64; 3]; 12] = [
    [1.0, 1.0, 0.0],
    [-1.0, 1.0, 0.0],
    [1.0, -1.0, 0.0],
    [-1.0, -1.0, 0.0],
    [1.0, 0.0, 1.0],
    [-1.0, 0.0, 1.0],
    [1.0, 0.0, -1.0],
    [-1.0, 0.0, -1.0],
    [0.0, 1.0, 1.0],
    [0.0, -1.0, 1.0],
    [0.0, 1.0, -1.0],
    [0.0, -1.0, -1.0],
];

/// ⌊x⌋ without a libm call (baseline x86-64 has no rounding instruction),
/// for |x| < 2⁶³.
#[inline(always)]
fn floor_fast(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x { t - 1.0 } else { t }
}

/// Quintic fade 6t⁵ − 15t⁴ + 10t³ (zero first and second derivatives at the
/// lattice, so the noise has no visible grid).
#[inline(always)]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Seeded 3-D gradient noise on a lattice of spacing 1 (a shuffled
/// permutation of 256 entries picks each lattice point's gradient; the
/// pattern repeats every 256 units).
#[derive(Clone, Debug)]
pub struct Noise {
    perm: [u8; 512],
}

impl Noise {
    pub fn new(seed: u64) -> Noise {
        let mut p: Vec<u8> = (0..=255u8).collect();
        let mut r = Rng::new(seed);
        for i in (1..256).rev() {
            let j = r.int(0, i as u64) as usize;
            p.swap(i, j);
        }
        let mut perm = [0u8; 512];
        for i in 0..512 {
            perm[i] = p[i & 255];
        }
        Noise { perm }
    }

    #[inline(always)]
    fn corner(&self, i: usize, j: usize, k: usize, x: f64, y: f64, z: f64) -> f64 {
        let p = &self.perm;
        let h = p[p[p[i & 255] as usize + (j & 255)] as usize + (k & 255)] as usize;
        let g = GRADIENTS[h % 12];
        g[0] * x + g[1] * y + g[2] * z
    }

    /// The noise at `p`: smooth, zero at every lattice point, values within
    /// about ±1.
    pub fn at(&self, p: DVec3) -> f64 {
        let (fx, fy, fz) = (floor_fast(p.x), floor_fast(p.y), floor_fast(p.z));
        // Lattice indices modulo 256 (two's complement wraps negatives).
        let (i, j, k) = (fx as i64 as usize, fy as i64 as usize, fz as i64 as usize);
        let (x, y, z) = (p.x - fx, p.y - fy, p.z - fz);
        let (u, v, w) = (fade(x), fade(y), fade(z));
        let lerp = |a: f64, b: f64, t: f64| a + t * (b - a);
        let c = |di: usize, dj: usize, dk: usize| {
            self.corner(
                i.wrapping_add(di),
                j.wrapping_add(dj),
                k.wrapping_add(dk),
                x - di as f64,
                y - dj as f64,
                z - dk as f64,
            )
        };
        let x00 = lerp(c(0, 0, 0), c(1, 0, 0), u);
        let x10 = lerp(c(0, 1, 0), c(1, 1, 0), u);
        let x01 = lerp(c(0, 0, 1), c(1, 0, 1), u);
        let x11 = lerp(c(0, 1, 1), c(1, 1, 1), u);
        lerp(lerp(x00, x10, v), lerp(x01, x11, v), w)
    }

    /// Fractal sum of `octaves` noises, each at twice the frequency and
    /// `gain` times the amplitude of the previous one, normalised by the sum
    /// of the amplitudes (values stay within about ±1 whatever the count).
    pub fn fbm(&self, p: DVec3, octaves: u32, gain: f64) -> f64 {
        let (mut sum, mut amp, mut norm, mut q) = (0.0, 1.0, 0.0, p);
        for o in 0..octaves {
            // A per-octave offset keeps the octaves' lattices apart.
            sum += amp * self.at(q + DVec3::new(17.31, -9.77, 5.13) * o as f64);
            norm += amp;
            amp *= gain;
            q *= 2.0;
        }
        if norm > 0.0 { sum / norm } else { 0.0 }
    }
}

/// `t` mapped smoothly from [e0, e1] to [0, 1] (Hermite), clamped outside.
#[inline]
pub fn smoothstep(e0: f64, e1: f64, t: f64) -> f64 {
    if e1 <= e0 {
        return if t >= e1 { 1.0 } else { 0.0 };
    }
    let x = ((t - e0) / (e1 - e0)).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generators_are_seeded_and_in_range() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let xs: Vec<f64> = (0..1000).map(|_| a.uniform()).collect();
        let ys: Vec<f64> = (0..1000).map(|_| b.uniform()).collect();
        assert_eq!(xs, ys);
        assert!(xs.iter().all(|&x| (0.0..1.0).contains(&x)));
        let mean = xs.iter().sum::<f64>() / 1000.0;
        assert!((mean - 0.5).abs() < 0.05, "{mean}");
        let mut c = Rng::new(8);
        let n: Vec<f64> = (0..20_000).map(|_| c.normal()).collect();
        let m = n.iter().sum::<f64>() / n.len() as f64;
        let sd = (n.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n.len() as f64).sqrt();
        assert!(m.abs() < 0.03 && (sd - 1.0).abs() < 0.03, "{m} {sd}");
        for _ in 0..1000 {
            let k = c.int(3, 5);
            assert!((3..=5).contains(&k));
        }
        let hashed: Vec<f64> = (0..20_000).map(|i| normal_at(3, i) as f64).collect();
        let sd = (hashed.iter().map(|v| v * v).sum::<f64>() / 20_000.0).sqrt();
        assert!((sd - 1.0).abs() < 0.03, "{sd}");
        assert_eq!(normal_at(3, 17), normal_at(3, 17));
        assert_ne!(normal_at(3, 17), normal_at(4, 17));
    }

    #[test]
    fn gradient_noise_is_smooth_bounded_and_zero_on_the_lattice() {
        let n = Noise::new(1);
        assert_eq!(n.at(DVec3::new(3.0, -2.0, 5.0)), 0.0);
        let mut max: f64 = 0.0;
        let mut sum = 0.0;
        let mut rng = Rng::new(2);
        for _ in 0..20_000 {
            let q = DVec3::new(
                rng.range(-50.0, 50.0),
                rng.range(-50.0, 50.0),
                rng.range(-50.0, 50.0),
            );
            let v = n.at(q);
            max = max.max(v.abs());
            sum += v;
            // Continuity: a step of 1e-4 changes the value by a bounded slope.
            let dv = (n.at(q + DVec3::splat(1e-4)) - v).abs();
            assert!(dv < 1e-3, "{dv}");
        }
        assert!(max > 0.5 && max <= 1.5, "{max}");
        assert!((sum / 20_000.0).abs() < 0.02, "mean {}", sum / 20_000.0);
        assert_ne!(
            n.at(DVec3::new(0.3, 0.2, 0.1)),
            Noise::new(2).at(DVec3::new(0.3, 0.2, 0.1))
        );
        let f = n.fbm(DVec3::new(0.3, 0.2, 0.1), 6, 0.5);
        assert!(f.abs() <= 1.0);
        assert_eq!(floor_fast(-2.5), -3.0);
        assert_eq!(floor_fast(2.5), 2.0);
        assert_eq!(floor_fast(-3.0), -3.0);
        assert_eq!(smoothstep(0.0, 1.0, 0.5), 0.5);
        assert_eq!(smoothstep(0.0, 1.0, -3.0), 0.0);
    }
}
