//! In-memory tier: a dashmap bounded in bytes with least-recently-used eviction.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use dashmap::DashMap;

use crate::data::Value;
use crate::key::Key;

struct Slot {
    value: Value,
    bytes: usize,
    last_used: AtomicU64,
}

pub struct MemoryCache {
    map: DashMap<Key, Slot>,
    total: AtomicUsize,
    limit: usize,
    clock: AtomicU64,
}

impl MemoryCache {
    pub fn new(limit_bytes: usize) -> Self {
        MemoryCache { map: DashMap::new(), total: AtomicUsize::new(0), limit: limit_bytes, clock: AtomicU64::new(0) }
    }

    pub fn get(&self, key: &Key) -> Option<Value> {
        let slot = self.map.get(key)?;
        slot.last_used.store(self.clock.fetch_add(1, Ordering::Relaxed), Ordering::Relaxed);
        Some(slot.value.clone())
    }

    pub fn contains(&self, key: &Key) -> bool {
        self.map.contains_key(key)
    }

    /// Stores a value; values larger than the whole budget are not kept.
    pub fn insert(&self, key: Key, value: Value) {
        let bytes = value.size_bytes();
        if bytes > self.limit {
            return;
        }
        let tick = self.clock.fetch_add(1, Ordering::Relaxed);
        if let Some(old) = self.map.insert(key, Slot { value, bytes, last_used: AtomicU64::new(tick) }) {
            self.total.fetch_sub(old.bytes, Ordering::Relaxed);
        }
        self.total.fetch_add(bytes, Ordering::Relaxed);
        self.evict(key);
    }

    fn evict(&self, keep: Key) {
        while self.total.load(Ordering::Relaxed) > self.limit {
            let oldest = self
                .map
                .iter()
                .filter(|e| *e.key() != keep)
                .min_by_key(|e| e.value().last_used.load(Ordering::Relaxed))
                .map(|e| *e.key());
            match oldest.and_then(|k| self.map.remove(&k)) {
                Some((_, slot)) => {
                    self.total.fetch_sub(slot.bytes, Ordering::Relaxed);
                }
                None => break,
            }
        }
    }

    pub fn bytes(&self) -> usize {
        self.total.load(Ordering::Relaxed)
    }

    pub fn len(&self) -> usize {
        self.map.len()
    }

    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Data;
    use std::sync::Arc;

    struct Blob(usize);
    impl Data for Blob {
        fn summary(&self) -> String {
            format!("{} bytes", self.0)
        }
        fn size_bytes(&self) -> usize {
            self.0
        }
    }

    fn key(i: u8) -> Key {
        Key([i; 32])
    }

    #[test]
    fn least_recently_used_entry_is_evicted_first() {
        let c = MemoryCache::new(250);
        c.insert(key(1), Arc::new(Blob(100)));
        c.insert(key(2), Arc::new(Blob(100)));
        assert!(c.get(&key(1)).is_some()); // 1 is now more recent than 2
        c.insert(key(3), Arc::new(Blob(100)));
        assert!(c.contains(&key(1)));
        assert!(!c.contains(&key(2)));
        assert!(c.contains(&key(3)));
        assert!(c.bytes() <= 250);
    }

    #[test]
    fn values_larger_than_the_budget_are_not_kept() {
        let c = MemoryCache::new(10);
        c.insert(key(1), Arc::new(Blob(100)));
        assert!(c.is_empty());
    }
}
