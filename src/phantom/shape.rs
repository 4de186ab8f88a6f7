//! Geometry shared by the phantoms: platform-independent elementary functions, a seeded random
//! source, primitives (ellipsoids, capsules), random poses and smooth random deformation fields.
//!
//! Everything here uses only `+ − × ÷` and `sqrt` on f64, evaluated in a fixed order. IEEE 754
//! rounds those exactly, so a phantom is bit-identical on every platform; the platform's libm
//! (`sin`, `exp`, `ln`) is not, which is why this file carries its own.

use glam::{DMat3, DVec3};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Elementary functions from basic arithmetic only (see the module note).
pub mod dmath {
    pub const PI: f64 = std::f64::consts::PI;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    const PIO2_HI: f64 = 1.570_796_326_734_125_6;
    const PIO2_LO: f64 = 6.077_100_506_506_192e-11;

    /// Degrees to radians.
    pub fn radians(deg: f64) -> f64 {
        deg * (PI / 180.0)
    }

    /// e^x, relative error ~1e-16; clamped to the normal f64 range.
    pub fn exp(x: f64) -> f64 {
        if x.is_nan() {
            return x;
        }
        let x = x.clamp(-700.0, 700.0);
        let k = (x * std::f64::consts::LOG2_E).round();
        let r = (x - k * LN2_HI) - k * LN2_LO;
        // Taylor series to degree 14 in nested form: 1 + r(1 + r/2(1 + r/3(...))), |r| <= 0.35.
        let mut p = 1.0;
        let mut n = 14.0;
        while n > 0.5 {
            p = 1.0 + r * p / n;
            n -= 1.0;
        }
        p * pow2(k as i64)
    }

    /// 2^k for k in the normal exponent range.
    fn pow2(k: i64) -> f64 {
        let k = k.clamp(-1022, 1023);
        f64::from_bits(((k + 1023) as u64) << 52)
    }

    /// Natural logarithm for x > 0 (returns −∞ for 0 and NaN for negative or NaN input).
    pub fn ln(x: f64) -> f64 {
        if x.is_nan() || x < 0.0 {
            return f64::NAN;
        }
        if x == 0.0 {
            return f64::NEG_INFINITY;
        }
        if x.is_infinite() {
            return x;
        }
        let (mut x, mut e) = (x, 0i64);
        if x < f64::MIN_POSITIVE {
            x *= 18_014_398_509_481_984.0; // 2^54
            e -= 54;
        }
        let bits = x.to_bits();
        e += ((bits >> 52) & 0x7ff) as i64 - 1023;
        let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
        if m > std::f64::consts::SQRT_2 {
            m *= 0.5;
            e += 1;
        }
        // ln m = 2 atanh(z), z = (m−1)/(m+1), |z| <= 0.172.
        let z = (m - 1.0) / (m + 1.0);
        let s = z * z;
        let mut p = 0.0;
        let mut k = 25.0;
        while k > 0.5 {
            p = 1.0 / k + s * p;
            k -= 2.0;
        }
        let ef = e as f64;
        (ef * LN2_HI + 2.0 * z * p) + ef * LN2_LO
    }

    /// (sin x, cos x), accurate to ~1e-16 for |x| < 1e6.
    pub fn sin_cos(x: f64) -> (f64, f64) {
        if !x.is_finite() {
            return (f64::NAN, f64::NAN);
        }
        let q = (x * (1.0 / PIO2_HI)).round();
        let r = (x - q * PIO2_HI) - q * PIO2_LO;
        let r2 = r * r;
        // Taylor to degree 17 / 18 on |r| <= pi/4.
        let mut s = 0.0;
        let mut c = 0.0;
        let mut n = 18.0;
        while n > 1.5 {
            // c accumulates even terms, s odd terms.
            c = 1.0 - r2 * c / (n * (n - 1.0));
            s = 1.0 - r2 * s / ((n + 1.0) * n);
            n -= 2.0;
        }
        let s = r * s;
        match (q as i64).rem_euclid(4) {
            0 => (s, c),
            1 => (c, -s),
            2 => (-s, -c),
            _ => (-c, s),
        }
    }
}

/// Seeded random source: ChaCha8 (same stream on every platform), with separate streams so
/// that, say, changing the noise level does not change the anatomy.
pub struct Rng {
    inner: ChaCha8Rng,
    spare: Option<f64>,
}

impl Rng {
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut inner = ChaCha8Rng::seed_from_u64(seed);
        inner.set_stream(stream);
        Self { inner, spare: None }
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.inner.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unit()
    }

    /// Uniform in [c − h, c + h).
    pub fn around(&mut self, c: f64, h: f64) -> f64 {
        self.range(c - h, c + h)
    }

    pub fn coin(&mut self) -> bool {
        self.inner.next_u64() >> 63 == 1
    }

    /// Standard normal (Marsaglia's polar method with the deterministic `ln`).
    pub fn normal(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        loop {
            let u = 2.0 * self.unit() - 1.0;
            let v = 2.0 * self.unit() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let f = (-2.0 * dmath::ln(s) / s).sqrt();
                self.spare = Some(v * f);
                return u * f;
            }
        }
    }

    /// Normal, clamped to ±3σ so that bounds derived from σ hold.
    pub fn normal_clamped(&mut self, sigma: f64) -> f64 {
        (self.normal() * sigma).clamp(-3.0 * sigma, 3.0 * sigma)
    }

    /// Uniform direction on the unit sphere.
    pub fn direction(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(self.normal(), self.normal(), self.normal());
            let l = v.length();
            if l > 1e-3 {
                return v / l;
            }
        }
    }
}

/// Axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: DVec3,
    pub max: DVec3,
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb {
        min: DVec3::splat(f64::INFINITY),
        max: DVec3::splat(f64::NEG_INFINITY),
    };

    pub fn union(self, o: Aabb) -> Aabb {
        Aabb {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    pub fn centre(&self) -> DVec3 {
        (self.min + self.max) * 0.5
    }

    pub fn contains(&self, p: DVec3) -> bool {
        p.x >= self.min.x
            && p.y >= self.min.y
            && p.z >= self.min.z
            && p.x <= self.max.x
            && p.y <= self.max.y
            && p.z <= self.max.z
    }

    /// Axis-aligned box of this box after rotating it by `rot` about the origin.
    pub fn rotated(&self, rot: &DMat3) -> Aabb {
        let mut out = Aabb::EMPTY;
        for c in 0..8 {
            let corner = DVec3::new(
                if c & 1 == 0 { self.min.x } else { self.max.x },
                if c & 2 == 0 { self.min.y } else { self.max.y },
                if c & 4 == 0 { self.min.z } else { self.max.z },
            );
            let p = *rot * corner;
            out = out.union(Aabb { min: p, max: p });
        }
        out
    }
}

/// Axis-aligned ellipsoid; `f(p) <= 1` inside.
#[derive(Clone, Copy, Debug)]
pub struct Ellipsoid {
    pub c: DVec3,
    pub r: DVec3,
}

impl Ellipsoid {
    pub fn new(c: DVec3, r: DVec3) -> Self {
        Self { c, r }
    }

    /// Normalised quadratic form: 1 on the surface.
    pub fn f(&self, p: DVec3) -> f64 {
        let d = (p - self.c) / self.r;
        d.dot(d)
    }

    pub fn contains(&self, p: DVec3) -> bool {
        self.f(p) <= 1.0
    }

    /// The same ellipsoid with every semi-axis grown by `mm` (an approximate offset surface).
    pub fn grown(&self, mm: f64) -> Self {
        Self {
            c: self.c,
            r: self.r + DVec3::splat(mm),
        }
    }

    pub fn aabb(&self) -> Aabb {
        Aabb {
            min: self.c - self.r,
            max: self.c + self.r,
        }
    }

    /// Exact axis-aligned box of the ellipsoid after rotating it by `rot` about the origin.
    pub fn rotated_aabb(&self, rot: &DMat3) -> Aabb {
        let t = rot.transpose(); // rows of rot as columns
        let h = DVec3::new(
            (t.x_axis * self.r).length(),
            (t.y_axis * self.r).length(),
            (t.z_axis * self.r).length(),
        );
        let c = *rot * self.c;
        Aabb {
            min: c - h,
            max: c + h,
        }
    }
}

/// Segment with a radius (a sausage): vessels, veins, outflow tracts.
#[derive(Clone, Copy, Debug)]
pub struct Capsule {
    pub a: DVec3,
    pub b: DVec3,
    pub r: f64,
}

impl Capsule {
    pub fn new(a: DVec3, b: DVec3, r: f64) -> Self {
        Self { a, b, r }
    }

    /// Squared distance to the segment.
    pub fn dist2(&self, p: DVec3) -> f64 {
        let ab = self.b - self.a;
        let l2 = ab.dot(ab);
        let t = if l2 > 0.0 {
            ((p - self.a).dot(ab) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = p - (self.a + ab * t);
        d.dot(d)
    }

    pub fn contains(&self, p: DVec3) -> bool {
        self.dist2(p) <= self.r * self.r
    }

    pub fn aabb(&self) -> Aabb {
        let r = DVec3::splat(self.r);
        Aabb {
            min: self.a.min(self.b) - r,
            max: self.a.max(self.b) + r,
        }
    }

    /// Exact axis-aligned box of the capsule after rotating it by `rot` about the origin.
    pub fn rotated_aabb(&self, rot: &DMat3) -> Aabb {
        Capsule::new(*rot * self.a, *rot * self.b, self.r).aabb()
    }
}

/// Many capsules with a coarse uniform grid over their boxes, so a point tests only the few
/// capsules near it (a lung vessel tree has ~100).
pub struct CapsuleSet {
    pub capsules: Vec<Capsule>,
    bounds: Aabb,
    cell: f64,
    n: [usize; 3],
    cells: Vec<Vec<u32>>,
}

impl CapsuleSet {
    pub fn new(capsules: Vec<Capsule>, cell: f64) -> Self {
        let bounds = capsules.iter().fold(Aabb::EMPTY, |b, c| b.union(c.aabb()));
        let cell = cell.max(1.0);
        if capsules.is_empty() {
            return Self {
                capsules,
                bounds,
                cell,
                n: [0; 3],
                cells: Vec::new(),
            };
        }
        let ext = bounds.max - bounds.min;
        let n = [0, 1, 2].map(|a| ((ext[a] / cell).ceil() as usize).clamp(1, 64));
        let mut cells = vec![Vec::new(); n[0] * n[1] * n[2]];
        for (id, c) in capsules.iter().enumerate() {
            let b = c.aabb();
            let lo = [0, 1, 2].map(|a| {
                (((b.min[a] - bounds.min[a]) / cell).floor().max(0.0) as usize).min(n[a] - 1)
            });
            let hi = [0, 1, 2].map(|a| {
                (((b.max[a] - bounds.min[a]) / cell).floor().max(0.0) as usize).min(n[a] - 1)
            });
            for k in lo[2]..=hi[2] {
                for j in lo[1]..=hi[1] {
                    for i in lo[0]..=hi[0] {
                        cells[i + n[0] * (j + n[1] * k)].push(id as u32);
                    }
                }
            }
        }
        Self {
            capsules,
            bounds,
            cell,
            n,
            cells,
        }
    }

    /// Index of the first capsule (in construction order) that contains `p`.
    pub fn find(&self, p: DVec3) -> Option<usize> {
        if self.cells.is_empty() || !self.bounds.contains(p) {
            return None;
        }
        let idx = [0, 1, 2]
            .map(|a| (((p[a] - self.bounds.min[a]) / self.cell) as usize).min(self.n[a] - 1));
        let list = &self.cells[idx[0] + self.n[0] * (idx[1] + self.n[1] * idx[2])];
        list.iter()
            .map(|&i| i as usize)
            .find(|&i| self.capsules[i].contains(p))
    }

    pub fn contains(&self, p: DVec3) -> bool {
        self.find(p).is_some()
    }
}

/// Rotation by `angle` (radians) about the unit `axis` (Rodrigues).
pub fn rotation(axis: DVec3, angle: f64) -> DMat3 {
    let (s, c) = dmath::sin_cos(angle);
    let (x, y, z) = (axis.x, axis.y, axis.z);
    let t = 1.0 - c;
    DMat3::from_cols(
        DVec3::new(t * x * x + c, t * x * y + s * z, t * x * z - s * y),
        DVec3::new(t * x * y - s * z, t * y * y + c, t * y * z + s * x),
        DVec3::new(t * x * z + s * y, t * y * z - s * x, t * z * z + c),
    )
}

/// A random rotation of at most `max_deg` degrees about a uniformly random axis.
pub fn random_rotation(rng: &mut Rng, max_deg: f64) -> DMat3 {
    let axis = rng.direction();
    let angle = dmath::radians(max_deg) * rng.range(-1.0, 1.0);
    rotation(axis, angle)
}

/// An orthonormal right-handed frame whose third axis is `z` and whose first axis is as close
/// as possible to `x_hint`.
pub fn frame(x_hint: DVec3, z: DVec3) -> DMat3 {
    let z = z.normalize_or_zero();
    let x = (x_hint - z * x_hint.dot(z)).normalize_or_zero();
    DMat3::from_cols(x, z.cross(x), z)
}

/// Uniform cubic B-spline over [0, 1): weights of knots i−1, i, i+1, i+2 at fraction f.
pub fn bspline_weights(f: f64) -> [f64; 4] {
    let g = 1.0 - f;
    let f2 = f * f;
    let f3 = f2 * f;
    [
        g * g * g / 6.0,
        (3.0 * f3 - 6.0 * f2 + 4.0) / 6.0,
        (-3.0 * f3 + 3.0 * f2 + 3.0 * f + 1.0) / 6.0,
        f3 / 6.0,
    ]
}

/// A smooth random vector field: cubic B-spline over a coarse lattice of random control
/// vectors. Low frequency by construction (no feature shorter than the knot step), C², and
/// bounded by the largest control value because B-spline weights are a partition of unity.
#[derive(Clone, Debug)]
pub struct SplineField {
    origin: DVec3,
    step: f64,
    n: [usize; 3],
    values: Vec<DVec3>,
}

/// Per-axis B-spline support of one voxel coordinate: first knot and four weights.
#[derive(Clone, Copy, Debug)]
pub struct Support {
    first: usize,
    w: [f64; 4],
}

impl SplineField {
    /// Field covering `region` (any point of it, plus one step of margin) with knot spacing
    /// `step` mm and control components ~ N(0, sigma²) clamped to ±3σ (so no component of the
    /// field exceeds 3σ); `sigma` = 0 gives zero.
    pub fn random(rng: &mut Rng, region: Aabb, step: f64, sigma: f64) -> Self {
        let ext = region.max - region.min;
        // At most ~50 knots per axis, whatever the field of view (bounds memory and time).
        let step = step.max(ext.max_element() / 48.0).max(1e-3);
        let origin = region.min - DVec3::splat(2.0 * step);
        let n = [0, 1, 2].map(|a| ((ext[a] / step).ceil().max(0.0) as usize).min(64) + 5);
        let count = n[0] * n[1] * n[2];
        let mut values = Vec::with_capacity(count);
        for _ in 0..count {
            let v = if sigma > 0.0 {
                DVec3::new(
                    rng.normal_clamped(sigma),
                    rng.normal_clamped(sigma),
                    rng.normal_clamped(sigma),
                )
            } else {
                DVec3::ZERO
            };
            values.push(v);
        }
        Self {
            origin,
            step,
            n,
            values,
        }
    }

    /// B-spline support of world coordinate `x` along axis `a`.
    pub fn support(&self, a: usize, x: f64) -> Support {
        let u = ((x - self.origin[a]) / self.step).clamp(1.0, (self.n[a] - 3) as f64);
        let i = u.floor();
        let first = (i as usize).saturating_sub(1).min(self.n[a] - 4);
        Support {
            first,
            w: bspline_weights(u - i),
        }
    }

    fn at(&self, i: usize, j: usize, k: usize) -> DVec3 {
        self.values[i + self.n[0] * (j + self.n[1] * k)]
    }

    /// The field at one point.
    pub fn eval(&self, p: DVec3) -> DVec3 {
        let sx = self.support(0, p.x);
        let sy = self.support(1, p.y);
        let sz = self.support(2, p.z);
        let mut acc = DVec3::ZERO;
        for c in 0..4 {
            let mut acc_y = DVec3::ZERO;
            for b in 0..4 {
                let mut acc_x = DVec3::ZERO;
                for a in 0..4 {
                    acc_x += self.at(sx.first + a, sy.first + b, sz.first + c) * sx.w[a];
                }
                acc_y += acc_x * sy.w[b];
            }
            acc += acc_y * sz.w[c];
        }
        acc
    }

    /// Evaluates the field on a grid whose voxel centres have world coordinates
    /// `axes[0][i], axes[1][j], axes[2][k]` (axis-aligned lattice), one z-slice at a time:
    /// `f(k, slice)` gets the nx·ny values of slice k, x fastest. Separable, so ~12 flops a
    /// voxel instead of 192 (summed in another order than `eval`, so equal to ~1e-15).
    pub fn for_each_slice(&self, axes: [&[f64]; 3], mut f: impl FnMut(usize, &[DVec3])) {
        let sup: [Vec<Support>; 3] =
            [0, 1, 2].map(|a| axes[a].iter().map(|&x| self.support(a, x)).collect());
        let (nx, ny) = (axes[0].len(), axes[1].len());
        let (cx, cy) = (self.n[0], self.n[1]);
        let mut plane = vec![DVec3::ZERO; cx * cy];
        let mut row = vec![DVec3::ZERO; cx];
        let mut slice = vec![DVec3::ZERO; nx * ny];
        for (k, sz) in sup[2].iter().enumerate() {
            // Contract z for every lattice column, then y per row, then x per voxel.
            for b in 0..cy {
                for a in 0..cx {
                    let mut acc = DVec3::ZERO;
                    for c in 0..4 {
                        acc += self.at(a, b, sz.first + c) * sz.w[c];
                    }
                    plane[a + cx * b] = acc;
                }
            }
            for (j, sy) in sup[1].iter().enumerate() {
                for (a, r) in row.iter_mut().enumerate() {
                    let mut acc = DVec3::ZERO;
                    for b in 0..4 {
                        acc += plane[a + cx * (sy.first + b)] * sy.w[b];
                    }
                    *r = acc;
                }
                for (i, sx) in sup[0].iter().enumerate() {
                    let mut acc = DVec3::ZERO;
                    for a in 0..4 {
                        acc += row[sx.first + a] * sx.w[a];
                    }
                    slice[i + nx * j] = acc;
                }
            }
            f(k, &slice);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elementary_functions_match_std_closely() {
        for i in -400..400 {
            let x = i as f64 * 0.037;
            let (s, c) = dmath::sin_cos(x);
            assert!((s - x.sin()).abs() < 1e-15, "sin {x}");
            assert!((c - x.cos()).abs() < 1e-15, "cos {x}");
            let e = dmath::exp(x);
            assert!(
                (e - x.exp()).abs() <= 1e-15 * x.exp(),
                "exp {x}: {e} vs {}",
                x.exp()
            );
        }
        for i in 1..2000 {
            let x = i as f64 * 0.0123 + 1e-9;
            assert!(
                (dmath::ln(x) - x.ln()).abs() < 2e-15 * x.ln().abs().max(1.0),
                "ln {x}"
            );
        }
        assert!((dmath::ln(1e-310) - 1e-310f64.ln()).abs() < 1e-12);
        assert!(dmath::ln(-1.0).is_nan() && dmath::ln(0.0) == f64::NEG_INFINITY);
        assert!(dmath::exp(1000.0).is_finite());
    }

    #[test]
    fn normals_have_unit_variance_and_streams_differ() {
        let mut r = Rng::new(7, 0);
        let n = 200_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let v = r.normal();
            s += v;
            s2 += v * v;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.01,
            "mean {mean} var {var}"
        );
        assert_ne!(Rng::new(7, 0).unit(), Rng::new(7, 1).unit());
        assert_eq!(Rng::new(7, 3).unit(), Rng::new(7, 3).unit());
    }

    #[test]
    fn rotation_is_orthonormal_and_bounded() {
        let mut r = Rng::new(1, 0);
        for _ in 0..100 {
            let m = random_rotation(&mut r, 15.0);
            assert!((m.determinant() - 1.0).abs() < 1e-12);
            assert!((m * m.transpose() - DMat3::IDENTITY).abs_diff_eq(DMat3::ZERO, 1e-12));
            // trace = 1 + 2 cos(angle) >= 1 + 2 cos 15°
            assert!(
                m.x_axis.x + m.y_axis.y + m.z_axis.z
                    >= 1.0 + 2.0 * dmath::radians(15.0).cos() - 1e-9
            );
        }
    }

    #[test]
    fn separable_field_matches_pointwise_and_is_bounded() {
        let mut r = Rng::new(3, 0);
        let region = Aabb {
            min: DVec3::splat(-30.0),
            max: DVec3::splat(30.0),
        };
        let field = SplineField::random(&mut r, region, 20.0, 4.0);
        let ax: Vec<f64> = (0..7).map(|i| -33.0 + 11.0 * i as f64).collect();
        let ay: Vec<f64> = (0..5).map(|i| -20.0 + 9.5 * i as f64).collect();
        let az: Vec<f64> = (0..4).map(|i| -25.0 + 17.0 * i as f64).collect();
        let mut max_err: f64 = 0.0;
        field.for_each_slice([&ax, &ay, &az], |k, s| {
            for j in 0..ay.len() {
                for i in 0..ax.len() {
                    let p = DVec3::new(ax[i], ay[j], az[k]);
                    let e = field.eval(p);
                    max_err = max_err.max((e - s[i + ax.len() * j]).abs().max_element());
                    // Clamped controls (±3σ) and a partition of unity bound the field.
                    assert!(e.abs().max_element() <= 3.0 * 4.0 + 1e-12);
                }
            }
        });
        assert!(max_err < 1e-12, "{max_err}");
    }

    #[test]
    fn rotated_boxes_hold_the_rotated_shapes() {
        let mut r = Rng::new(9, 0);
        let rot = random_rotation(&mut r, 60.0);
        let e = Ellipsoid::new(DVec3::new(3.0, -2.0, 5.0), DVec3::new(10.0, 4.0, 7.0));
        let b = e.rotated_aabb(&rot);
        let mut tight = Aabb::EMPTY;
        for _ in 0..20_000 {
            let p = e.c + r.direction() * e.r; // on the surface
            let q = rot * p;
            assert!(
                b.min.cmple(q + DVec3::splat(1e-9)).all()
                    && b.max.cmpge(q - DVec3::splat(1e-9)).all()
            );
            tight = tight.union(Aabb { min: q, max: q });
        }
        assert!(
            (tight.max - b.max).abs().max_element() < 0.3
                && (tight.min - b.min).abs().max_element() < 0.3
        );
    }

    #[test]
    fn capsule_set_finds_what_brute_force_finds() {
        let mut r = Rng::new(5, 0);
        let caps: Vec<Capsule> = (0..40)
            .map(|_| {
                let a = DVec3::new(
                    r.around(0.0, 50.0),
                    r.around(0.0, 50.0),
                    r.around(0.0, 50.0),
                );
                Capsule::new(a, a + r.direction() * r.range(5.0, 30.0), r.range(1.0, 6.0))
            })
            .collect();
        let set = CapsuleSet::new(caps.clone(), 12.0);
        for _ in 0..5000 {
            let p = DVec3::new(
                r.around(0.0, 60.0),
                r.around(0.0, 60.0),
                r.around(0.0, 60.0),
            );
            assert_eq!(set.contains(p), caps.iter().any(|c| c.contains(p)));
        }
    }
}
