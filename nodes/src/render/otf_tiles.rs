//! The pixels of an on-the-fly transmittance map (PVR 15.8), under a memory budget.
//!
//! Pixels are traced the first time a shadow lookup needs them, in tiles of `TILE`².
//! A pixel is a pure function of its position (it seeds its own random stream), so a
//! tile can be let go and traced again later with the same bits: the budget bounds
//! memory without changing the image, at the cost of retracing.
//!
//! Lookups go through a small per-thread table of recently used tiles, which costs no
//! atomic operation on a hit. On a miss the thread locks the tile's slot in the shared
//! table and takes its tile (making an empty one the first time), and the slot is marked
//! used. Bytes are counted as pixels are traced; past the budget the shared table lets
//! tiles go in clock order (a tile used since the hand last passed gets a second
//! chance), and a tile is freed when the last per-thread table holding it moves on.
//! Memory is then the budget plus at most `RECENT` tiles per thread.

use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use crate::util::lookup_curve::LookupCurve;

/// How a pixel is traced: its curve from its position.
type Trace<'a> = dyn Fn(usize, usize) -> LookupCurve + 'a;

/// Tile side, in pixels.
pub const TILE: usize = 8;
/// Tiles each thread keeps at hand (direct-mapped by map and tile).
const RECENT: usize = 256;
/// Bytes a tile's slots take before any pixel is traced.
const TILE_BYTES: usize = TILE * TILE * std::mem::size_of::<OnceLock<LookupCurve>>();

/// Cache-line aligned, with the counters on a line of their own: a trace counting its
/// bytes does not disturb the other thread's lookups of neighbouring pixels.
#[repr(C, align(64))]
struct Tile {
    /// In the tile itself, not behind another pointer: one dependent load less per lookup.
    pixels: [OnceLock<LookupCurve>; TILE * TILE],
    counts: TileCounts,
}

#[repr(align(64))]
struct TileCounts {
    /// Bytes this tile has added to the resident count (while it is resident).
    bytes: AtomicUsize,
    /// Still in the shared table: pixels traced after it left are not counted.
    resident: AtomicBool,
}

/// Statistics counters (pixels traced, tiles let go, the most bytes held), read by tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TileStats {
    pub traced: u64,
    pub evicted: u64,
    pub peak_bytes: usize,
}

pub struct TileCache {
    id: u64,
    tiles_x: usize,
    slots: Box<[Mutex<Option<Arc<Tile>>>]>,
    used: Box<[AtomicBool]>,
    resident_bytes: AtomicUsize,
    budget: usize,
    hand: Mutex<usize>,
    traced: AtomicU64,
    evicted: AtomicU64,
    peak_bytes: AtomicUsize,
}

/// A thread's tiles at hand, direct-mapped by cache id and tile: per entry the key
/// (cache id, tile; 0 for none), the tile, and each of its pixels' lookup hints
/// (`LookupCurve::interpolate_hinted`). Three arrays, so that a quad across two tiles
/// can hold both while it updates their hints.
struct Recent {
    keys: [(u64, usize); RECENT],
    tiles: [Option<Arc<Tile>>; RECENT],
    hints: [[u16; TILE * TILE]; RECENT],
}

thread_local! {
    static RECENT_TILES: RefCell<Recent> = const {
        RefCell::new(Recent {
            keys: [(0, 0); RECENT],
            tiles: [const { None }; RECENT],
            hints: [[0; TILE * TILE]; RECENT],
        })
    };
}

/// Cache ids start at 1, so that 0 marks an empty per-thread entry.
static NEXT_ID: AtomicU64 = AtomicU64::new(1);

impl TileCache {
    /// Tiles for a `width`×`height` map, holding at most about `budget` bytes.
    pub fn new(width: usize, height: usize, budget: usize) -> Self {
        let (tiles_x, tiles_y) = (width.div_ceil(TILE), height.div_ceil(TILE));
        let n = tiles_x * tiles_y;
        TileCache {
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            tiles_x,
            slots: (0..n).map(|_| Mutex::new(None)).collect(),
            used: (0..n).map(|_| AtomicBool::new(false)).collect(),
            resident_bytes: AtomicUsize::new(0),
            budget,
            hand: Mutex::new(0),
            traced: AtomicU64::new(0),
            evicted: AtomicU64::new(0),
            peak_bytes: AtomicUsize::new(0),
        }
    }

    /// The bytes its traced pixels may hold before tiles are let go.
    pub fn budget(&self) -> usize {
        self.budget
    }

    pub fn stats(&self) -> TileStats {
        TileStats {
            traced: self.traced.load(Ordering::Relaxed),
            evicted: self.evicted.load(Ordering::Relaxed),
            peak_bytes: self.peak_bytes.load(Ordering::Relaxed),
        }
    }

    /// `f` with this thread's tiles at hand, for a few lookups in a row (one access to
    /// the thread's table for all of them).
    #[inline]
    pub fn lookups<R>(&self, f: impl FnOnce(&mut Lookups) -> R) -> R {
        RECENT_TILES.with(|recent| {
            // A nested lookup (none is known) would find the table borrowed: it just
            // does not keep tiles at hand.
            let mut recent = recent.try_borrow_mut().ok();
            f(&mut Lookups { cache: self, recent: recent.as_deref_mut() })
        })
    }

    /// `f` of pixel (x, y)'s curve and this thread's lookup hint for it, tracing the
    /// curve with `trace` if it is not at hand.
    #[cfg(test)]
    fn with_pixel<R>(
        &self,
        x: usize,
        y: usize,
        trace: impl Fn(usize, usize) -> LookupCurve,
        f: impl FnOnce(&LookupCurve, &mut u16) -> R,
    ) -> R {
        self.lookups(|l| l.with_pixel(x, y, &trace, f))
    }
}

/// Lookups with a thread's tiles at hand (`TileCache::lookups`).
pub struct Lookups<'a> {
    cache: &'a TileCache,
    recent: Option<&'a mut Recent>,
}

impl Lookups<'_> {
    /// `f` of pixel (x, y)'s curve and this thread's lookup hint for it (0 when the tile
    /// was not at hand), tracing the curve with `trace` if it is not traced yet.
    #[inline]
    pub fn with_pixel<R>(
        &mut self,
        x: usize,
        y: usize,
        trace: &impl Fn(usize, usize) -> LookupCurve,
        f: impl FnOnce(&LookupCurve, &mut u16) -> R,
    ) -> R {
        let c = self.cache;
        let (t, p) = (c.tile_of(x, y), pixel_of(x, y));
        match self.recent.as_deref_mut() {
            Some(recent) => {
                let e = c.at_hand(recent, t);
                f(c.pixel_in(held(&recent.tiles, e), x, y, trace), &mut recent.hints[e][p])
            }
            None => f(c.pixel_in(&c.shared(t), x, y, trace), &mut 0),
        }
    }

    /// `value` of the four pixels of a bilinear lookup, (x0, y0), (x1, y0), (x0, y1)
    /// and (x1, y1) in that order, as `with_pixel` gives each. Mostly all four lie in one
    /// tile: it is then found in this thread's table once, not four times; a quad across
    /// a tile's edge finds each of its two tiles once.
    #[inline]
    pub fn quad<R>(
        &mut self,
        [x0, x1]: [usize; 2],
        [y0, y1]: [usize; 2],
        trace: impl Fn(usize, usize) -> LookupCurve,
        value: impl Fn(&LookupCurve, &mut u16) -> R,
    ) -> [R; 4] {
        let c = self.cache;
        // The tiles' columns and rows: the quad crosses a column edge, a row edge or both.
        let ([tx0, tx1], [ty0, ty1]) = ([x0 / TILE, x1 / TILE], [y0 / TILE, y1 / TILE]);
        let (across_x, across_y) = (tx0 != tx1, ty0 != ty1);
        let t = tx0 + ty0 * c.tiles_x;
        let Some(recent) = self.recent.as_deref_mut().filter(|_| !(across_x && across_y)) else {
            // No table at hand, or at a tile's corner (four tiles): pixel by pixel.
            let mut at = |x, y| self.with_pixel(x, y, &trace, &value);
            return [at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1)];
        };
        if !across_x && !across_y {
            let e = c.at_hand(recent, t);
            let (tile, hints) = (held(&recent.tiles, e), &mut recent.hints[e]);
            let mut at = |x: usize, y: usize| {
                let p = pixel_of(x, y);
                value(c.pixel_in(tile, x, y, &trace), &mut hints[p])
            };
            return [at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1)];
        }
        // Across one edge: two pixels in each of two tiles, both at hand at once.
        let t_next = if across_x { tx1 + ty0 * c.tiles_x } else { tx0 + ty1 * c.tiles_x };
        let (e, e_next) = (c.at_hand(recent, t), c.at_hand(recent, t_next));
        if recent.keys[e] != (c.id, t) {
            // The second tile put the first out of their shared entry: pixel by pixel.
            let mut at = |x, y| self.with_pixel(x, y, &trace, &value);
            return [at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1)];
        }
        let Recent { tiles, hints, .. } = recent;
        let (tile, tile_next) = (held(tiles, e), held(tiles, e_next));
        let mut at = |tile: &Tile, e: usize, x: usize, y: usize| {
            let p = pixel_of(x, y);
            value(c.pixel_in(tile, x, y, &trace), &mut hints[e][p])
        };
        if across_x {
            // Column x0 in one tile, x1 in the next.
            [at(tile, e, x0, y0), at(tile_next, e_next, x1, y0), at(tile, e, x0, y1), at(tile_next, e_next, x1, y1)]
        } else {
            // Row y0 in one tile, y1 in the next.
            [at(tile, e, x0, y0), at(tile, e, x1, y0), at(tile_next, e_next, x0, y1), at(tile_next, e_next, x1, y1)]
        }
    }
}

/// The tile held in entry `e` of a thread's table (`TileCache::at_hand` filled it).
#[inline(always)]
fn held(tiles: &[Option<Arc<Tile>>; RECENT], e: usize) -> &Tile {
    match &tiles[e] {
        Some(tile) => tile,
        None => unreachable!("an entry at hand holds its tile"),
    }
}

/// Pixel (x, y)'s index within its tile.
#[inline(always)]
fn pixel_of(x: usize, y: usize) -> usize {
    x % TILE + (y % TILE) * TILE
}

impl TileCache {
    #[inline(always)]
    fn tile_of(&self, x: usize, y: usize) -> usize {
        x / TILE + (y / TILE) * self.tiles_x
    }

    /// The entry of this thread's table that holds tile t, where the tile is put (from
    /// the shared table) if it is not there.
    #[inline(always)]
    fn at_hand(&self, recent: &mut Recent, t: usize) -> usize {
        let e = (self.id as usize).wrapping_mul(31).wrapping_add(t) % RECENT;
        if recent.keys[e] == (self.id, t) {
            // Marked used for the clock (a load first: no write while marked).
            if !self.used[t].load(Ordering::Relaxed) {
                self.used[t].store(true, Ordering::Relaxed);
            }
        } else {
            recent.keys[e] = (self.id, t);
            recent.tiles[e] = Some(self.shared(t));
            recent.hints[e] = [0; TILE * TILE];
        }
        e
    }

    /// Pixel (x, y)'s curve in `tile`, traced with `trace` first if it is not yet.
    #[inline(always)]
    fn pixel_in<'t>(&self, tile: &'t Tile, x: usize, y: usize, trace: &Trace) -> &'t LookupCurve {
        // The traced case first, alone, and the untraced one given plain arguments: a
        // closure's captures would be stored before the test, by every lookup.
        match tile.pixels[pixel_of(x, y)].get() {
            Some(curve) => curve,
            None => self.trace_into(tile, x, y, trace),
        }
    }

    /// `pixel_in` for a pixel not traced yet (or being traced by another thread).
    #[cold]
    #[inline(never)]
    fn trace_into<'t>(&self, tile: &'t Tile, x: usize, y: usize, trace: &Trace) -> &'t LookupCurve {
        tile.pixels[pixel_of(x, y)].get_or_init(|| {
            let curve = trace(x, y);
            self.traced.fetch_add(1, Ordering::Relaxed);
            if tile.counts.resident.load(Ordering::Acquire) {
                tile.counts.bytes.fetch_add(curve.bytes(), Ordering::Relaxed);
                self.add_bytes(curve.bytes());
            }
            curve
        })
    }

    /// Tile t from the shared table, made (empty) if it is not there.
    fn shared(&self, t: usize) -> Arc<Tile> {
        self.used[t].store(true, Ordering::Relaxed);
        let mut slot = self.slots[t].lock().unwrap_or_else(|e| e.into_inner());
        if let Some(tile) = &*slot {
            return tile.clone();
        }
        let tile = Arc::new(Tile {
            pixels: [const { OnceLock::new() }; TILE * TILE],
            counts: TileCounts { bytes: AtomicUsize::new(TILE_BYTES), resident: AtomicBool::new(true) },
        });
        *slot = Some(tile.clone());
        drop(slot);
        self.add_bytes(TILE_BYTES);
        tile
    }

    fn add_bytes(&self, n: usize) {
        let now = self.resident_bytes.fetch_add(n, Ordering::Relaxed) + n;
        self.peak_bytes.fetch_max(now, Ordering::Relaxed);
        if now > self.budget {
            self.evict();
        }
    }

    /// Lets tiles go, in clock order, until the resident bytes are 7/8 of the budget.
    fn evict(&self) {
        // One evicting thread at a time; the others go on tracing.
        let Ok(mut hand) = self.hand.try_lock() else { return };
        let target = self.budget / 8 * 7;
        let n = self.slots.len();
        // Two turns of the clock clear every used mark, so this ends.
        for _ in 0..2 * n {
            if self.resident_bytes.load(Ordering::Relaxed) <= target {
                break;
            }
            let t = *hand;
            *hand = (t + 1) % n;
            if self.used[t].swap(false, Ordering::Relaxed) {
                continue;
            }
            let taken = self.slots[t].lock().unwrap_or_else(|e| e.into_inner()).take();
            if let Some(tile) = taken {
                tile.counts.resident.store(false, Ordering::Release);
                self.resident_bytes.fetch_sub(tile.counts.bytes.load(Ordering::Relaxed), Ordering::Relaxed);
                self.evicted.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::util::curve::ColorCurve;

    /// Pixel (x, y)'s curve: two samples, the second x + 1000 y.
    fn curve(x: usize, y: usize) -> LookupCurve {
        let mut c = ColorCurve::default();
        c.add(0.0, [1.0, 1.0, 0.5]);
        c.add(1.0, [(x + 1000 * y) as f32, 0.0, 0.0]);
        LookupCurve::from(&c)
    }

    fn read(cache: &TileCache, x: usize, y: usize) -> f32 {
        cache.with_pixel(x, y, curve, |c, hint| c.interpolate_hinted(2.0, hint)[0])
    }

    #[test]
    fn pixels_are_traced_once_and_read_back() {
        let cache = TileCache::new(100, 50, usize::MAX);
        for _ in 0..3 {
            for (x, y) in [(0, 0), (99, 49), (8, 7), (37, 20)] {
                assert_eq!(read(&cache, x, y), (x + 1000 * y) as f32);
            }
        }
        let s = cache.stats();
        assert_eq!((s.traced, s.evicted), (4, 0));
        // Four tiles' slots and four curves.
        assert_eq!(s.peak_bytes, 4 * TILE_BYTES + 4 * curve(0, 0).bytes());
    }

    #[test]
    fn a_budget_bounds_memory_and_retraces_the_same_values() {
        let budget = 6 * (TILE_BYTES + TILE * TILE * curve(0, 0).bytes());
        let cache = TileCache::new(256, 256, budget);
        for pass in 0..2 {
            for y in 0..256 {
                for x in 0..256 {
                    assert_eq!(read(&cache, x, y), (x + 1000 * y) as f32, "pass {pass}");
                }
            }
        }
        // Quads, whose tiles come and go the same way.
        for y in (0..256).step_by(2) {
            for x in (0..256).step_by(2) {
                let got =
                    cache.lookups(|l| l.quad([x, x + 1], [y, y + 1], curve, |c, h| c.interpolate_hinted(2.0, h)[0]));
                assert_eq!(got[3], (x + 1 + 1000 * (y + 1)) as f32);
            }
        }
        let s = cache.stats();
        assert!(s.evicted > 1000, "{s:?}");
        assert!(s.traced > 3 * 256 * 256 - 1000, "evicted tiles are traced again: {s:?}");
        // The budget, plus at most one pixel's worth before eviction runs.
        assert!(s.peak_bytes <= budget + TILE_BYTES + curve(0, 0).bytes(), "{s:?} over {budget}");
    }

    /// A quad reads what four `with_pixel` reads do, in one tile or across tiles, and
    /// traces each pixel once.
    #[test]
    fn quads_read_the_four_pixels() {
        let cache = TileCache::new(40, 30, usize::MAX);
        let mut n = 0;
        for y0 in 0..29 {
            for x0 in 0..39 {
                let (xs, ys) = ([x0, x0 + (x0 % 3 != 0) as usize], [y0, y0 + (y0 % 4 != 3) as usize]);
                let got = cache.lookups(|l| l.quad(xs, ys, curve, |c, hint| c.interpolate_hinted(2.0, hint)[0]));
                let want = [(xs[0], ys[0]), (xs[1], ys[0]), (xs[0], ys[1]), (xs[1], ys[1])];
                assert_eq!(got, want.map(|(x, y)| (x + 1000 * y) as f32), "at {xs:?} {ys:?}");
                n += 1;
            }
        }
        assert!(n > 1000);
        assert_eq!(cache.stats().traced, 40 * 30);
        // Nested (the thread's table taken): the same values through the shared table.
        let got =
            cache.lookups(|_| cache.lookups(|l| l.quad([7, 8], [3, 4], curve, |c, h| c.interpolate_hinted(2.0, h)[0])));
        assert_eq!(got, [3007.0, 3008.0, 4007.0, 4008.0]);
    }

    /// In a map 256 tiles wide, a tile and the one below it share an entry of the
    /// thread's table: a quad across their edge still reads its four pixels, and keeps
    /// reading them as its tiles put each other out.
    #[test]
    fn quads_across_tiles_that_share_an_entry_read_the_four_pixels() {
        let cache = TileCache::new(RECENT * TILE, 2 * TILE, usize::MAX);
        for pass in 0..2 {
            for x0 in (0..RECENT * TILE - 1).step_by(5) {
                let (xs, ys) = ([x0, x0 + 1], [TILE - 1, TILE]);
                let got = cache.lookups(|l| l.quad(xs, ys, curve, |c, hint| c.interpolate_hinted(2.0, hint)[0]));
                let want = [(xs[0], ys[0]), (xs[1], ys[0]), (xs[0], ys[1]), (xs[1], ys[1])];
                assert_eq!(got, want.map(|(x, y)| (x + 1000 * y) as f32), "pass {pass} at {xs:?} {ys:?}");
            }
        }
        // Each pixel went to its own tile: the rows beside those read hold their own.
        for x in (0..RECENT * TILE).step_by(5) {
            for y in [TILE - 2, 2 * TILE - 1] {
                assert_eq!(read(&cache, x, y), (x + 1000 * y) as f32, "at {x} {y}");
            }
        }
    }

    #[test]
    fn threads_share_the_tiles() {
        let cache = TileCache::new(64, 64, usize::MAX);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    for y in 0..64 {
                        for x in 0..64 {
                            assert_eq!(read(&cache, x, y), (x + 1000 * y) as f32);
                        }
                    }
                });
            }
        });
        assert_eq!(cache.stats().traced, 64 * 64);
    }
}
