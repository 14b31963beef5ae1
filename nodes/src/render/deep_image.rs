//! Deep images (PVR 15.6, `DeepImage`): one fixed-sample transmittance curve per pixel.

use glam::Vec3A;
use pvr_engine::{Compressed, Decoder, Encoder};

use crate::util::curve::ColorCurve;
use crate::util::lookup_curve::LookupCurve;
use crate::util::unpack_once::{decompress_on_threads, UnpackOnce};
use crate::util::zeroed::zeroed;

#[derive(Clone, Debug, PartialEq)]
pub struct DeepImage {
    pub width: usize,
    pub height: usize,
    pub num_samples: usize,
    pub pixels: Vec<ColorCurve>,
}

impl DeepImage {
    pub fn new(width: usize, height: usize, num_samples: usize) -> Self {
        DeepImage { width, height, num_samples, pixels: vec![ColorCurve::default(); width * height] }
    }

    /// Bilinear lookup at raster (x, y) and depth z. Pixel i sits at coordinate i (no
    /// half-pixel shift, as in PVR); a pixel never set reads 0. (Shadow lookups use
    /// `LookupDeepImage::lerp`; this is the reference its tests compare with.)
    #[cfg(test)]
    pub fn lerp(&self, rs_x: f32, rs_y: f32, z: f32) -> [f32; 3] {
        bilinear(self.width, self.height, rs_x, rs_y, |x, y| self.pixels[x + y * self.width].interpolate(z))
    }

    pub fn bytes(&self) -> usize {
        self.pixels.iter().map(|p| p.samples.len() * 16).sum::<usize>() + self.pixels.len() * 24
    }

    pub fn encode_into(&self, enc: &mut Encoder) {
        encode_framed(enc, [self.width, self.height, self.num_samples], |px| self.encode_pixels(px));
    }

    fn encode_pixels(&self, enc: &mut Encoder) {
        for p in &self.pixels {
            enc.u32(p.samples.len() as u32);
            for (t, v) in &p.samples {
                enc.f32(*t);
                for c in v {
                    enc.f32(*c);
                }
            }
        }
    }

    pub fn decode_from(dec: &mut Decoder) -> Result<DeepImage, String> {
        let ([width, height, num_samples], pixels) = read_frame(dec)?;
        let pixels = parse_pixels([width, height], &pixels.to_vec()?, |dec| {
            let k = dec.u32()? as usize;
            let mut samples = Vec::with_capacity(k.min(1 << 16));
            for _ in 0..k {
                samples.push((dec.f32()?, [dec.f32()?, dec.f32()?, dec.f32()?]));
            }
            Ok(ColorCurve { samples })
        })?;
        Ok(DeepImage { width, height, num_samples, pixels })
    }
}

/// A deep image kept for shadow lookups: each pixel a `LookupCurve` (grey pixels in half
/// the memory, no search per lookup). Its encoding keeps grey pixels grey too: a pixel's
/// sample count has `GREY` set, and one value per sample follows its positions.
#[derive(Clone, Debug, PartialEq)]
pub struct LookupDeepImage {
    pub width: usize,
    pub height: usize,
    pub num_samples: usize,
    pub pixels: Vec<LookupCurve>,
}

impl LookupDeepImage {
    /// `DeepImage::lerp`'s value, bit for bit.
    #[inline]
    pub fn lerp(&self, rs_x: f32, rs_y: f32, z: f32) -> [f32; 3] {
        bilinear(self.width, self.height, rs_x, rs_y, |x, y| self.pixels[x + y * self.width].interpolate(z))
    }

    pub fn bytes(&self) -> usize {
        self.pixels.iter().map(LookupCurve::bytes).sum::<usize>()
            + self.pixels.len() * std::mem::size_of::<LookupCurve>()
    }

    pub fn mean_samples(&self) -> f64 {
        self.pixels.iter().map(LookupCurve::len).sum::<usize>() as f64 / self.pixels.len().max(1) as f64
    }

    pub fn encode_into(&self, enc: &mut Encoder) {
        encode_framed(enc, [self.width, self.height, self.num_samples], |px| self.encode_pixels(px));
    }

    fn encode_pixels(&self, enc: &mut Encoder) {
        for p in &self.pixels {
            let n = p.len();
            enc.u32(n as u32 | if p.is_grey() { GREY } else { 0 });
            for i in 0..n {
                enc.f32(p.sample(i).0);
            }
            for i in 0..n {
                let v = p.sample(i).1;
                let channels = if p.is_grey() { &v[..1] } else { &v[..] };
                for c in channels {
                    enc.f32(*c);
                }
            }
        }
    }

    pub fn decode_from(dec: &mut Decoder) -> Result<LookupDeepImage, String> {
        let (size, pixels) = read_frame(dec)?;
        LookupDeepImage::from_frame(size, &pixels.to_vec()?)
    }

    /// Reads an image whose pixels stay packed until first used (a disk-cache entry,
    /// whose checksum has passed; see [`crate::util::unpack_once`]), and its width,
    /// height and sample count.
    pub fn decode_lazy(dec: &mut Decoder) -> Result<([usize; 3], UnpackOnce<LookupDeepImage>), String> {
        let (size, pixels) = read_frame(dec)?;
        let (len, pixels) = (pixels.checked_len()?, pixels.into_owned());
        let map = UnpackOnce::later(move || {
            let mut bytes = zeroed::<u8>(len);
            decompress_on_threads(&pixels, &mut bytes)?;
            LookupDeepImage::from_frame(size, &bytes)
        });
        Ok((size, map))
    }

    /// The image of a frame's size and decompressed pixels.
    fn from_frame([width, height, num_samples]: [usize; 3], bytes: &[u8]) -> Result<LookupDeepImage, String> {
        let pixels = parse_pixels([width, height], bytes, |dec| {
            let head = dec.u32()?;
            let (n, grey) = ((head & !GREY) as usize, head & GREY != 0);
            // The encoding is the curve's own layout (positions, then values): read in
            // one piece, with no intermediate curve.
            let words = n.checked_mul(if grey { 2 } else { 4 }).ok_or("implausible deep pixel size")?;
            let bytes = dec.bytes(words.checked_mul(4).ok_or("implausible deep pixel size")?)?;
            let word = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            let (positions, values) = bytes.split_at(4 * n);
            Ok(LookupCurve::from_parts(positions.chunks_exact(4).map(word), values.chunks_exact(4).map(word), n, grey))
        })?;
        Ok(LookupDeepImage { width, height, num_samples, pixels })
    }
}

/// Both deep images' encoding: width, height and sample count, then the pixels (written
/// by `pixels`) LZ4-compressed; pixels the volume misses are constant curves, which
/// compress to almost nothing.
fn encode_framed(enc: &mut Encoder, size: [usize; 3], pixels: impl FnOnce(&mut Encoder)) {
    for d in size {
        enc.u64(d as u64);
    }
    let mut px = Encoder::standalone();
    pixels(&mut px);
    enc.compressed(&px.into_bytes());
}

/// `encode_framed`'s size, and its pixels still compressed.
fn read_frame<'a>(dec: &mut Decoder<'a>) -> Result<([usize; 3], Compressed<'a>), String> {
    let size = [dec.u64()? as usize, dec.u64()? as usize, dec.u64()? as usize];
    size[0].checked_mul(size[1]).filter(|c| *c <= 1 << 28).ok_or("implausible deep image size")?;
    Ok((size, dec.compressed()?))
}

/// The width × height pixels in a frame's decompressed `bytes`, each read with `pixel`.
fn parse_pixels<P>(
    [width, height]: [usize; 2],
    bytes: &[u8],
    mut pixel: impl FnMut(&mut Decoder) -> Result<P, String>,
) -> Result<Vec<P>, String> {
    let px = &mut Decoder::new(bytes, vec![]);
    let mut pixels = Vec::with_capacity(width * height);
    for _ in 0..width * height {
        pixels.push(pixel(px)?);
    }
    px.finish()?;
    Ok(pixels)
}

/// Set in an encoded `LookupDeepImage` pixel's sample count: one value per sample.
const GREY: u32 = 1 << 31;

/// PVR `DeepImage::lerp`'s bilinear blend of four pixel values: floor/ceil of the raster
/// coordinate, clamped to the image.
#[inline]
pub fn bilinear(
    width: usize,
    height: usize,
    rs_x: f32,
    rs_y: f32,
    mut value: impl FnMut(usize, usize) -> [f32; 3],
) -> [f32; 3] {
    bilinear_quad(width, height, rs_x, rs_y, |[x0, x1], [y0, y1]| {
        [value(x0, y0), value(x1, y0), value(x0, y1), value(x1, y1)]
    })
}

/// `bilinear`, with the four corners' values found together: `values([x0, x1], [y0, y1])`
/// gives (x0, y0), (x1, y0), (x0, y1) and (x1, y1), in that order.
#[inline]
pub fn bilinear_quad(
    width: usize,
    height: usize,
    rs_x: f32,
    rs_y: f32,
    values: impl FnOnce([usize; 2], [usize; 2]) -> [[f32; 3]; 4],
) -> [f32; 3] {
    let q = Quad::of(width, height, rs_x, rs_y);
    q.blend(values(q.xs, q.ys))
}

/// The four pixels a bilinear lookup reads, (xs[0], ys[0]) the floor of the raster
/// position and (xs[1], ys[1]) its ceiling, clamped to the image, and the weights
/// toward the second.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quad {
    pub xs: [usize; 2],
    pub ys: [usize; 2],
    fx: f32,
    fy: f32,
}

impl Quad {
    /// The quad of any raster position: negative or NaN coordinates clamp to 0, large
    /// ones to the last pixel.
    #[inline]
    pub fn of(width: usize, height: usize, rs_x: f32, rs_y: f32) -> Self {
        // clamp(floor(v)) and clamp(ceil(v)) without libm: for v >= 0 the cast is the
        // floor, and negative (or NaN) values clamp to 0 either way. Through i64, whose
        // conversions are single instructions; values past i64 clamp to n - 1 all the same.
        let lo = |v: f32, n: usize| (v.max(0.0) as i64 as usize).min(n - 1);
        let hi = |v: f32, n: usize| {
            let t = v.max(0.0);
            let i = t as i64;
            (if (i as f32) < t { i.saturating_add(1) } else { i } as usize).min(n - 1)
        };
        let (x0, x1) = (lo(rs_x, width), hi(rs_x, width));
        let (y0, y1) = (lo(rs_y, height), hi(rs_y, height));
        // Through i64 as above: the same value, so the same rounding, in one instruction.
        let (fx, fy) = (rs_x - x0 as i64 as f32, rs_y - y0 as i64 as f32);
        Quad { xs: [x0, x1], ys: [y0, y1], fx, fy }
    }

    /// `of` for a position inside the image (what the map lookups test first): the same
    /// quad, without the clamps below zero and the saturating conversions that other
    /// positions need (a saturating `as` is six instructions an axis, 2% of a lookup's).
    ///
    /// # Safety
    /// 0 ≤ rs_x ≤ width and 0 ≤ rs_y ≤ height (so neither is NaN), width and height
    /// below 2^63.
    #[inline(always)]
    pub unsafe fn inside(width: usize, height: usize, rs_x: f32, rs_y: f32) -> Self {
        debug_assert!((0.0..=width as f32).contains(&rs_x) && (0.0..=height as f32).contains(&rs_y));
        // For v ≥ 0 the truncation is the floor, and the ceiling one more where that is
        // below v. Conversions through i64, single instructions (as `of`'s).
        let axis = |v: f32, n: usize| {
            // SAFETY: 0 ≤ v ≤ n < 2^63 (the caller's promise): the truncation fits an i64.
            let i = unsafe { v.to_int_unchecked::<i64>() };
            let lo = (i as usize).min(n - 1);
            let hi = (i as usize).wrapping_add(((i as f32) < v) as usize).min(n - 1);
            (lo, hi, v - lo as i64 as f32)
        };
        let (x0, x1, fx) = axis(rs_x, width);
        let (y0, y1, fy) = axis(rs_y, height);
        Quad { xs: [x0, x1], ys: [y0, y1], fx, fy }
    }

    /// PVR `DeepImage::lerp`'s blend of the corners' values, (x0, y0), (x1, y0),
    /// (x0, y1) and (x1, y1) in that order.
    #[inline(always)]
    pub fn blend(&self, [a, b, c, d]: [[f32; 3]; 4]) -> [f32; 3] {
        // `lerp32` per channel, the three in one vector: the same operations per lane.
        let lerp = |a: Vec3A, b: Vec3A, t: f32| a * (1.0 - t) + b * t;
        let v = Vec3A::from_array;
        lerp(lerp(v(a), v(b), self.fx), lerp(v(c), v(d), self.fx), self.fy).to_array()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::math::lerp32;

    #[test]
    fn bilinear_corners_are_the_floor_and_ceil_of_the_position() {
        let old = |v: f32, n: usize| [v.floor(), v.ceil()].map(|x| (x.max(0.0) as usize).min(n - 1));
        let mut rng = crate::util::rand::Rand48::new(3);
        for v in [0.0f32, 0.5, 1.0, 7.0, 7.5, 9.99, -0.5, -3.0, 1e9, 3e19, f32::INFINITY, f32::NAN]
            .into_iter()
            .chain((0..10_000).map(|_| rng.nextf_range(-2.0, 12.0) as f32))
        {
            let pick = |x: usize, _| [x as f32, 0.0, 0.0];
            let [lo, hi] = old(v, 10);
            let got = bilinear(10, 1, v, 0.0, pick)[0];
            let fx = v - lo as f32;
            let want = lerp32(lerp32(lo as f32, hi as f32, fx), lerp32(lo as f32, hi as f32, fx), 0.0);
            assert_eq!(got.to_bits(), want.to_bits(), "at {v}");
        }
    }

    /// The blend is `lerp32` channel by channel, bit for bit, over random corners and
    /// fractions (channels apart, and 0, 1 and the ends among the fractions).
    #[test]
    fn blend_is_lerp_per_channel() {
        let mut rng = crate::util::rand::Rand48::new(9);
        let mut f = || rng.nextf_range(-0.5, 2.0) as f32;
        for i in 0..20_000 {
            let corners: [[f32; 3]; 4] = std::array::from_fn(|_| [f(), f() * 1e-3, f() * 7.0]);
            let (fx, fy) = match i % 4 {
                0 => (0.0, 1.0),
                1 => (1.0, 0.0),
                _ => (f().clamp(0.0, 1.0), f().clamp(0.0, 1.0)),
            };
            let q = Quad { xs: [0, 1], ys: [0, 1], fx, fy };
            let [a, b, c, d] = corners;
            let want: [f32; 3] = std::array::from_fn(|k| lerp32(lerp32(a[k], b[k], fx), lerp32(c[k], d[k], fx), fy));
            assert_eq!(q.blend(corners).map(f32::to_bits), want.map(f32::to_bits), "{corners:?} at ({fx}, {fy})");
        }
    }

    /// Inside the image, `Quad::inside` is `Quad::of`, at the edges, on the integers
    /// and between them.
    #[test]
    fn quads_inside_are_the_general_quads() {
        let mut rng = crate::util::rand::Rand48::new(5);
        for (w, h) in [(1, 1), (2, 3), (256, 128), (1 << 20, 7)] {
            let edges = |n: usize| {
                let n = n as f32;
                [0.0, f32::MIN_POSITIVE, 0.5, 1.0, n - 1.0, n.next_down(), n, (n - 1.0).next_up()]
            };
            let xs: Vec<f32> =
                edges(w).into_iter().chain((0..2_000).map(|_| rng.nextf_range(0.0, w as f64) as f32)).collect();
            let ys: Vec<f32> =
                edges(h).into_iter().chain((0..50).map(|_| rng.nextf_range(0.0, h as f64) as f32)).collect();
            for &x in xs.iter().filter(|x| (0.0..=w as f32).contains(*x)) {
                for &y in ys.iter().filter(|y| (0.0..=h as f32).contains(*y)) {
                    // SAFETY: the filters keep x in [0, w] and y in [0, h].
                    let inside = unsafe { Quad::inside(w, h, x, y) };
                    assert_eq!(inside, Quad::of(w, h, x, y), "{w}x{h} at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn lookup_blends_pixels_at_integer_coordinates() {
        let mut d = DeepImage::new(2, 1, 2);
        d.pixels[0] = ColorCurve::constant([1.0; 3]);
        d.pixels[1] = ColorCurve::constant([0.0; 3]);
        assert_eq!(d.lerp(0.0, 0.0, 1.0), [1.0; 3]);
        assert_eq!(d.lerp(0.25, 0.0, 1.0), [0.75; 3]);
        assert_eq!(d.lerp(1.5, 0.0, 1.0), [0.0; 3]);
    }

    #[test]
    fn encoding_round_trips() {
        let mut d = DeepImage::new(2, 2, 3);
        d.pixels[3] = ColorCurve { samples: vec![(1.0, [1.0; 3]), (2.0, [0.5, 0.25, 0.125])] };
        let mut e = Encoder::standalone();
        d.encode_into(&mut e);
        let b = e.into_bytes();
        assert_eq!(DeepImage::decode_from(&mut Decoder::new(&b, vec![])).unwrap(), d);
        // The lookup form: a grey pixel beside a coloured one, round-tripped, reads as the
        // deep image does; the grey one is encoded in half the bytes.
        d.pixels[2] = ColorCurve { samples: vec![(0.5, [1.0; 3]), (1.5, [0.5; 3])] };
        let l = LookupDeepImage {
            width: 2,
            height: 2,
            num_samples: 3,
            pixels: d.pixels.iter().map(LookupCurve::from).collect(),
        };
        assert!(l.pixels[2].is_grey() && !l.pixels[3].is_grey());
        let mut e = Encoder::standalone();
        l.encode_into(&mut e);
        let b = e.into_bytes();
        let mut px = Encoder::standalone();
        l.encode_pixels(&mut px);
        assert_eq!(px.into_bytes().len(), 4 * 4 + 2 * 4 * 2 + 2 * 4 * 4);
        let back = LookupDeepImage::decode_from(&mut Decoder::new(&b, vec![])).unwrap();
        assert_eq!(back, l);
        // Read lazily: the size at once, the same pixels on first use.
        let (size, lazy) = LookupDeepImage::decode_lazy(&mut Decoder::new(&b, vec![])).unwrap();
        assert_eq!((size, lazy.if_unpacked()), ([2, 2, 3], None));
        assert_eq!(lazy.get(), &l);
        for (x, y, z) in [(0.0, 0.0, 1.5), (0.5, 0.5, 1.5), (1.0, 1.0, 0.5), (0.75, 1.0, 2.5), (0.2, 0.9, 1.0)] {
            assert_eq!(back.lerp(x, y, z), d.lerp(x, y, z));
        }
    }
}
