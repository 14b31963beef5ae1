//! Values read from the disk cache whose bulk stays packed until first use.
//!
//! A light's intensity edit re-mixes cached light images: the volume and the shadow maps
//! it depends on are read from the cache but never looked at. Decoding them anyway
//! (decompressing, faulting in their memory) was most of such an edit. An
//! [`UnpackOnce`] holds the packed form and unpacks it the first time `get` is called.
//!
//! Unpacking runs on plain threads ([`on_threads`]), not rayon's: it runs inside a
//! `OnceLock` initialiser, and a rayon worker waiting there on a join could steal a task
//! that reads the same value and re-enter the initialiser (a deadlock).

use std::sync::{Mutex, OnceLock};

use pvr_engine::{decompress_piece, Compressed};

type Unpack<T> = Box<dyn FnOnce() -> Result<T, String> + Send>;

pub struct UnpackOnce<T> {
    value: OnceLock<T>,
    packed: Mutex<Option<Unpack<T>>>,
}

impl<T> UnpackOnce<T> {
    /// A value that is already unpacked.
    pub fn ready(value: T) -> Self {
        UnpackOnce { value: OnceLock::from(value), packed: Mutex::new(None) }
    }

    /// A value `unpack` makes on first use. It must not fail but for a bug: callers pass
    /// data whose checksum has passed (a disk-cache entry).
    pub fn later(unpack: impl FnOnce() -> Result<T, String> + Send + 'static) -> Self {
        UnpackOnce { value: OnceLock::new(), packed: Mutex::new(Some(Box::new(unpack))) }
    }

    #[inline]
    pub fn get(&self) -> &T {
        self.value.get_or_init(|| {
            let unpack = self.packed.lock().unwrap_or_else(|p| p.into_inner()).take();
            // A failure is an internal error: the engine reports the panic against the
            // node that read the value.
            match unpack.map(|f| f()) {
                Some(Ok(value)) => value,
                Some(Err(e)) => panic!("cached data failed to unpack: {e}"),
                None => panic!("cached data failed to unpack before"),
            }
        })
    }

    pub fn get_mut(&mut self) -> &mut T {
        self.get();
        self.value.get_mut().unwrap_or_else(|| unreachable!("get() just set it"))
    }

    /// The value if it is unpacked already (for what can be answered without it).
    pub fn if_unpacked(&self) -> Option<&T> {
        self.value.get()
    }
}

/// Decompresses `c` into `out` (its size), its chunks split between plain threads.
pub fn decompress_on_threads(c: &Compressed, out: &mut [u8]) -> Result<(), String> {
    on_threads(c.pieces(out)?, |(o, i)| decompress_piece(o, i))
}

/// Runs `f` on each item, the items split in order between one plain thread per core of
/// the current pool (see the module notes for why not rayon).
pub fn on_threads<T: Send>(items: Vec<T>, f: impl Fn(T) -> Result<(), String> + Sync) -> Result<(), String> {
    let threads = rayon::current_num_threads().clamp(1, items.len().max(1));
    let per = items.len().div_ceil(threads);
    let mut items = items.into_iter();
    let groups: Vec<Vec<T>> = (0..threads).map(|_| items.by_ref().take(per).collect()).collect();
    let f = &f;
    std::thread::scope(|s| {
        let mut groups = groups.into_iter();
        let mine = groups.next();
        let others: Vec<_> = groups.map(|g| s.spawn(move || g.into_iter().try_for_each(f))).collect();
        let first = mine.map_or(Ok(()), |g| g.into_iter().try_for_each(f));
        others
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err("unpacking panicked".into())))
            .fold(first, Result::and)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unpacks_once_on_first_get() {
        let calls = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let c = calls.clone();
        let v = UnpackOnce::later(move || {
            c.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            Ok(7)
        });
        assert_eq!(v.if_unpacked(), None);
        assert_eq!((*v.get(), *v.get()), (7, 7));
        assert_eq!(calls.load(std::sync::atomic::Ordering::SeqCst), 1);
        assert_eq!(UnpackOnce::ready(3).if_unpacked(), Some(&3));
    }

    #[test]
    fn on_threads_runs_every_item_and_reports_a_failure() {
        let sum = std::sync::atomic::AtomicUsize::new(0);
        on_threads((1..=100).collect(), |i: usize| {
            sum.fetch_add(i, std::sync::atomic::Ordering::SeqCst);
            Ok(())
        })
        .unwrap();
        assert_eq!(sum.into_inner(), 5050);
        let r = on_threads((0..10).collect(), |i: usize| if i == 7 { Err("seven".into()) } else { Ok(()) });
        assert_eq!(r, Err("seven".to_string()));
    }
}
