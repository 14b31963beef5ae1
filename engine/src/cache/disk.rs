//! Disk tier: a content-addressed store of immutable entry files.
//!
//! Layout: `<root>/v1/objects/<2 hex>/<64 hex>`, `<root>/v1/tmp/`, and the ledger of the
//! store's size, `<root>/v1/size`.
//!
//! Entry file:
//! ```text
//! magic "PVRGCACH" | format u32 | node-type len u32 + bytes | key [32]
//! | ref count u32 + refs [32]... | payload len u64 | zero padding to 64
//! | payload | blake3 of everything before [32]
//! ```
//!
//! An entry of another format (another build's) is a miss, left in place until this
//! build writes the key; anything else that fails to verify is damage, deleted.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, SystemTime};

use memmap2::Mmap;

use crate::key::Key;

const MAGIC: &[u8; 8] = b"PVRGCACH";
/// 2: payloads' compressed chunks are 64 KB, a chunk of zeros empty (`crate::codec`).
const FORMAT: u32 = 2;
/// Temporary files older than this belong to a dead writer.
const STALE_TMP: Duration = Duration::from_secs(3600);

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EntryError {
    #[error("corrupt cache entry {path}: {reason}")]
    Corrupt { path: String, reason: String },
    #[error("cache I/O error on {path}: {reason}")]
    Io { path: String, reason: String },
}

/// A verified entry, memory-mapped.
pub struct DiskEntry {
    pub node_type: String,
    pub refs: Vec<Key>,
    map: Mmap,
    payload: std::ops::Range<usize>,
}

impl std::fmt::Debug for DiskEntry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "DiskEntry({}, {} payload bytes)", self.node_type, self.payload.len())
    }
}

impl DiskEntry {
    pub fn payload(&self) -> &[u8] {
        &self.map[self.payload.clone()]
    }
}

#[derive(Debug, Default, Clone, PartialEq)]
pub struct CacheStats {
    pub entries: u64,
    pub bytes: u64,
    pub tmp_files: u64,
    pub by_type: std::collections::BTreeMap<String, (u64, u64)>,
}

pub struct DiskCache {
    root: PathBuf,
    limit: u64,
    /// One of this process's writers at a time keeps the ledger.
    ledger: Mutex<()>,
}

/// The ledger's file under the store's root: the store's bytes, and when they were last
/// counted by listing it. Listing a store of 20 000 entries took 60 ms, twice a light
/// edit's own time, so writers add their bytes to the ledger (under a file lock, which
/// also orders other processes' writers) rather than list the store. A listing resets it
/// after a collection, when it is missing or unreadable, and when it was counted more
/// than `RECOUNT` ago: that bounds what it misses (an entry whose writer died before
/// counting it, one deleted by hand, one an older build wrote).
const LEDGER: &str = "size";
const RECOUNT: Duration = Duration::from_secs(3600);

/// The ledger's contents: bytes, and the Unix second they were counted at.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Ledger {
    bytes: u64,
    counted: u64,
}

impl Ledger {
    fn parse(text: &str) -> Option<Ledger> {
        let mut words = text.strip_prefix("pvr-graph store size\n")?.split_whitespace();
        let (bytes, counted) = (words.next()?.parse().ok()?, words.next()?.parse().ok()?);
        words.next().is_none().then_some(Ledger { bytes, counted })
    }
    fn text(&self) -> String {
        format!("pvr-graph store size\n{} {}\n", self.bytes, self.counted)
    }
    /// Counted within `RECOUNT` of `now`, either way (a clock set back counts as stale).
    fn fresh(&self, now: u64) -> bool {
        now.abs_diff(self.counted) < RECOUNT.as_secs()
    }
}

fn unix_now() -> u64 {
    SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

impl DiskCache {
    pub fn open(root: &Path, limit_bytes: u64) -> Result<DiskCache, EntryError> {
        let c = DiskCache { root: root.join("v1"), limit: limit_bytes, ledger: Mutex::new(()) };
        for d in [c.objects(), c.tmp()] {
            fs::create_dir_all(&d).map_err(|e| io_err(&d, e))?;
        }
        Ok(c)
    }

    /// `$PVR_CACHE_DIR`, else `$XDG_CACHE_HOME/pvr-graph`, else `~/.cache/pvr-graph`.
    pub fn default_root() -> PathBuf {
        if let Some(d) = std::env::var_os("PVR_CACHE_DIR") {
            return PathBuf::from(d);
        }
        if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
            return PathBuf::from(d).join("pvr-graph");
        }
        let home = std::env::var_os("HOME").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("."));
        home.join(".cache").join("pvr-graph")
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    fn objects(&self) -> PathBuf {
        self.root.join("objects")
    }
    fn tmp(&self) -> PathBuf {
        self.root.join("tmp")
    }
    pub fn runs_dir(&self) -> PathBuf {
        self.root.join("runs")
    }

    pub fn entry_path(&self, key: &Key) -> PathBuf {
        let hex = key.hex();
        self.objects().join(&hex[..2]).join(hex)
    }

    /// Whether an entry of this build's format is stored under `key` (from its first
    /// bytes; `read` verifies the rest).
    pub fn contains(&self, key: &Key) -> bool {
        use std::io::Read;
        let mut head = [0u8; 12];
        let read = fs::File::open(self.entry_path(key)).and_then(|mut f| f.read_exact(&mut head));
        read.is_ok() && entry_format(&head) == Some(FORMAT)
    }

    /// Writes an entry atomically (temporary file, then rename).
    pub fn write(&self, key: &Key, node_type: &str, refs: &[Key], payload: &[u8]) -> Result<(), EntryError> {
        let path = self.entry_path(key);
        let dir = path.parent().unwrap_or(&self.root).to_path_buf();
        fs::create_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
        let header = header(key, node_type, refs, payload.len() as u64);
        let sum = checksum(&[&header, payload]);
        let mut tmp = tempfile::NamedTempFile::new_in(self.tmp()).map_err(|e| io_err(&self.tmp(), e))?;
        let w = tmp.as_file_mut();
        w.write_all(&header)
            .and_then(|_| w.write_all(payload))
            .and_then(|_| w.write_all(sum.as_bytes()))
            .map_err(|e| io_err(&path, e))?;
        tmp.persist(&path).map_err(|e| io_err(&path, e.error))?;
        self.enforce_limit((header.len() + payload.len() + sum.as_bytes().len()) as u64);
        Ok(())
    }

    /// Reads and verifies an entry. `Ok(None)`: no entry. `Err(Corrupt)`: the entry was
    /// bad and has been deleted.
    pub fn read(&self, key: &Key) -> Result<Option<DiskEntry>, EntryError> {
        let path = self.entry_path(key);
        let file = match fs::File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io_err(&path, e)),
        };
        // SAFETY: entries are immutable once renamed into place; writers never modify a
        // published file (they replace it by rename, which keeps our mapping valid).
        let map = unsafe { Mmap::map(&file) }.map_err(|e| io_err(&path, e))?;
        // Another build's entry (an older format, or a newer one sharing the store) is a
        // miss, not damage: left for that build, replaced when this one writes the key.
        if entry_format(&map).is_some_and(|f| f != FORMAT) {
            return Ok(None);
        }
        match verify(&map, key) {
            Ok((node_type, refs, payload)) => {
                let _ = file.set_modified(SystemTime::now());
                Ok(Some(DiskEntry { node_type, refs, map, payload }))
            }
            Err(reason) => {
                let _ = fs::remove_file(&path);
                Err(EntryError::Corrupt { path: path.display().to_string(), reason })
            }
        }
    }

    /// The keys an entry references, from its header alone (no checksum pass).
    pub fn refs(&self, key: &Key) -> Option<Vec<Key>> {
        read_header(&self.entry_path(key)).map(|h| h.1)
    }

    /// Deletes an entry (used when its payload fails to decode).
    pub fn remove(&self, key: &Key) {
        let _ = fs::remove_file(self.entry_path(key));
    }

    fn entries(&self) -> Vec<(PathBuf, u64, SystemTime)> {
        let mut out = Vec::new();
        let Ok(dirs) = fs::read_dir(self.objects()) else {
            return out;
        };
        for d in dirs.flatten() {
            let Ok(files) = fs::read_dir(d.path()) else {
                continue;
            };
            for f in files.flatten() {
                if let Ok(m) = f.metadata() {
                    out.push((f.path(), m.len(), m.modified().unwrap_or(SystemTime::UNIX_EPOCH)));
                }
            }
        }
        out
    }

    pub fn stats(&self) -> CacheStats {
        let mut s = CacheStats::default();
        for (path, len, _) in self.entries() {
            s.entries += 1;
            s.bytes += len;
            let ty = read_type(&path).unwrap_or_else(|| "(unreadable)".into());
            let e = s.by_type.entry(ty).or_default();
            e.0 += 1;
            e.1 += len;
        }
        s.tmp_files = fs::read_dir(self.tmp()).map(|d| d.count() as u64).unwrap_or(0);
        s
    }

    /// Removes stale temporary files, then the least recently used entries until the
    /// store is within `limit`. Returns (entries removed, bytes freed).
    pub fn gc(&self, limit: u64) -> (u64, u64) {
        let _one = self.ledger.lock().unwrap_or_else(|e| e.into_inner());
        let mut file = self.open_ledger();
        let (n, freed, left) = self.collect(limit);
        if let Some(f) = file.as_mut() {
            write_ledger(f, Ledger { bytes: left, counted: unix_now() });
        }
        (n, freed)
    }

    /// `gc`'s work: (entries removed, bytes freed, bytes left).
    fn collect(&self, limit: u64) -> (u64, u64, u64) {
        if let Ok(d) = fs::read_dir(self.tmp()) {
            let now = SystemTime::now();
            for f in d.flatten() {
                let old = f
                    .metadata()
                    .and_then(|m| m.modified())
                    .map(|t| now.duration_since(t).unwrap_or_default() > STALE_TMP);
                if old.unwrap_or(false) {
                    let _ = fs::remove_file(f.path());
                }
            }
        }
        let mut entries = self.entries();
        let mut total: u64 = entries.iter().map(|e| e.1).sum();
        entries.sort_by_key(|e| e.2);
        let (mut n, mut freed) = (0, 0);
        for (path, len, _) in entries {
            if total <= limit {
                break;
            }
            if fs::remove_file(&path).is_ok() {
                total -= len;
                n += 1;
                freed += len;
            }
        }
        (n, freed, total)
    }

    /// Adds the `written` bytes to the ledger, and collects when the store is then over
    /// the limit. Without a ledger (it cannot be opened) the store is listed.
    fn enforce_limit(&self, written: u64) {
        let _one = self.ledger.lock().unwrap_or_else(|e| e.into_inner());
        let mut file = self.open_ledger();
        let now = unix_now();
        let ledger = match file.as_mut().and_then(read_ledger) {
            Some(l) if l.fresh(now) => Ledger { bytes: l.bytes + written, counted: l.counted },
            // A listing holds the entry just written.
            _ => Ledger { bytes: self.entries().iter().map(|e| e.1).sum(), counted: now },
        };
        let ledger =
            if ledger.bytes > self.limit { Ledger { bytes: self.collect(self.limit).2, counted: now } } else { ledger };
        if let Some(f) = file.as_mut() {
            write_ledger(f, ledger);
        }
    }

    fn ledger_path(&self) -> PathBuf {
        self.root.join(LEDGER)
    }

    /// The ledger's file, locked against other processes until it is dropped. Where
    /// the file system has no locks it is kept unlocked: racing writers can then lose
    /// each other's bytes, which the next recount finds.
    fn open_ledger(&self) -> Option<fs::File> {
        let f = fs::File::options().read(true).write(true).create(true).truncate(false).open(self.ledger_path());
        f.ok().inspect(|f| {
            let _ = f.lock();
        })
    }

    /// Removes every entry and temporary file.
    pub fn clear(&self) -> Result<(), EntryError> {
        let _ = fs::remove_file(self.ledger_path());
        for d in [self.objects(), self.tmp(), self.runs_dir()] {
            if d.exists() {
                fs::remove_dir_all(&d).map_err(|e| io_err(&d, e))?;
            }
        }
        fs::create_dir_all(self.objects()).map_err(|e| io_err(&self.objects(), e))?;
        fs::create_dir_all(self.tmp()).map_err(|e| io_err(&self.tmp(), e))
    }
}

fn read_ledger(f: &mut fs::File) -> Option<Ledger> {
    use std::io::{Read, Seek};
    let mut text = String::new();
    f.seek(std::io::SeekFrom::Start(0)).ok()?;
    f.take(256).read_to_string(&mut text).ok()?;
    Ledger::parse(&text)
}

/// Rewrites the ledger in place (a failure leaves it unreadable or stale, so recounted).
fn write_ledger(f: &mut fs::File, l: Ledger) {
    use std::io::Seek;
    let _ =
        f.set_len(0).and_then(|_| f.seek(std::io::SeekFrom::Start(0))).and_then(|_| f.write_all(l.text().as_bytes()));
}

fn io_err(path: &Path, e: std::io::Error) -> EntryError {
    EntryError::Io { path: path.display().to_string(), reason: e.to_string() }
}

fn header(key: &Key, node_type: &str, refs: &[Key], payload_len: u64) -> Vec<u8> {
    let mut h = Vec::with_capacity(128);
    h.extend_from_slice(MAGIC);
    h.extend_from_slice(&FORMAT.to_le_bytes());
    h.extend_from_slice(&(node_type.len() as u32).to_le_bytes());
    h.extend_from_slice(node_type.as_bytes());
    h.extend_from_slice(&key.0);
    h.extend_from_slice(&(refs.len() as u32).to_le_bytes());
    for r in refs {
        h.extend_from_slice(&r.0);
    }
    h.extend_from_slice(&payload_len.to_le_bytes());
    while h.len() % 64 != 0 {
        h.push(0);
    }
    h
}

struct Reader<'a> {
    d: &'a [u8],
    p: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.p.checked_add(n).filter(|e| *e <= self.d.len()).ok_or("truncated header")?;
        let s = &self.d[self.p..end];
        self.p = end;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().map_err(|_| "bad u32")?))
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().map_err(|_| "bad u64")?))
    }
    fn key(&mut self) -> Result<Key, String> {
        let mut k = [0u8; 32];
        k.copy_from_slice(self.take(32)?);
        Ok(Key(k))
    }
}

/// The format an entry says it has, if it starts like an entry.
fn entry_format(d: &[u8]) -> Option<u32> {
    let (magic, rest) = d.split_first_chunk::<8>()?;
    let (format, _) = rest.split_first_chunk::<4>()?;
    (magic == MAGIC).then(|| u32::from_le_bytes(*format))
}

fn parse_header(d: &[u8]) -> Result<(String, Key, Vec<Key>, u64, usize), String> {
    let fmt = entry_format(d).ok_or("not a pvr-graph cache entry (bad magic, or shorter than one)")?;
    if fmt != FORMAT {
        return Err(format!("entry format {fmt}, this build reads {FORMAT}"));
    }
    let mut r = Reader { d, p: MAGIC.len() + 4 };
    let tlen = r.u32()? as usize;
    if tlen > 256 {
        return Err("implausible node type length".into());
    }
    let node_type = String::from_utf8(r.take(tlen)?.to_vec()).map_err(|_| "node type not UTF-8")?;
    let key = r.key()?;
    let nrefs = r.u32()? as usize;
    if nrefs > 4096 {
        return Err("implausible reference count".into());
    }
    let refs = (0..nrefs).map(|_| r.key()).collect::<Result<Vec<_>, _>>()?;
    let plen = r.u64()?;
    let start = r.p.div_ceil(64) * 64;
    Ok((node_type, key, refs, plen, start))
}

fn verify(d: &[u8], key: &Key) -> Result<(String, Vec<Key>, std::ops::Range<usize>), String> {
    let (node_type, k, refs, plen, start) = parse_header(d)?;
    if &k != key {
        return Err(format!("entry holds key {}, expected {}", k.short(), key.short()));
    }
    let end = (start as u64).checked_add(plen).ok_or("payload length overflows")?;
    if end + 32 != d.len() as u64 {
        return Err(format!("truncated or padded: {} bytes, header says {}", d.len(), end + 32));
    }
    let end = end as usize;
    let sum = checksum(&[&d[..end]]);
    if sum.as_bytes() != &d[end..] {
        return Err("checksum mismatch".into());
    }
    Ok((node_type, refs, start..end))
}

/// blake3 of the parts in order; large payloads are hashed on all cores.
fn checksum(parts: &[&[u8]]) -> blake3::Hash {
    let mut h = blake3::Hasher::new();
    for p in parts {
        if p.len() > 1 << 20 {
            h.update_rayon(p);
        } else {
            h.update(p);
        }
    }
    h.finalize()
}

fn read_header(path: &Path) -> Option<(String, Vec<Key>)> {
    use std::io::Read;
    let mut buf = Vec::new();
    fs::File::open(path).ok()?.take(64 * 1024).read_to_end(&mut buf).ok()?;
    parse_header(&buf).ok().map(|h| (h.0, h.2))
}

fn read_type(path: &Path) -> Option<String> {
    read_header(path).map(|h| h.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn store() -> (tempfile::TempDir, DiskCache) {
        let dir = tempfile::tempdir().unwrap();
        let c = DiskCache::open(dir.path(), u64::MAX).unwrap();
        (dir, c)
    }

    const K: Key = Key([7; 32]);

    #[test]
    fn written_entry_reads_back() {
        let (_d, c) = store();
        c.write(&K, "Modeler", &[Key([1; 32])], b"hello").unwrap();
        let e = c.read(&K).unwrap().unwrap();
        assert_eq!(e.payload(), b"hello");
        assert_eq!(e.node_type, "Modeler");
        assert_eq!(e.refs, vec![Key([1; 32])]);
    }

    #[test]
    fn truncated_entry_is_detected() {
        let (_d, c) = store();
        c.write(&K, "Modeler", &[], &[1u8; 1000]).unwrap();
        let p = c.entry_path(&K);
        let bytes = fs::read(&p).unwrap();
        fs::write(&p, &bytes[..bytes.len() - 100]).unwrap();
        assert!(matches!(c.read(&K), Err(EntryError::Corrupt { .. })));
        assert!(!p.exists(), "corrupt entry is deleted");
        assert!(c.read(&K).unwrap().is_none());
    }

    #[test]
    fn bitflipped_entry_is_detected() {
        let (_d, c) = store();
        c.write(&K, "Modeler", &[], &[1u8; 1000]).unwrap();
        let p = c.entry_path(&K);
        let mut bytes = fs::read(&p).unwrap();
        bytes[500] ^= 0x10;
        fs::write(&p, &bytes).unwrap();
        let err = c.read(&K).unwrap_err();
        assert!(err.to_string().contains("checksum mismatch"), "{err}");
    }

    #[test]
    fn foreign_entry_is_detected() {
        let (_d, c) = store();
        let p = c.entry_path(&K);
        fs::create_dir_all(p.parent().unwrap()).unwrap();
        fs::write(&p, b"this is not a cache entry at all, just some text").unwrap();
        assert!(c.read(&K).unwrap_err().to_string().contains("bad magic"));
        // An entry for another key copied under this name is also refused.
        c.write(&Key([9; 32]), "X", &[], b"abc").unwrap();
        fs::copy(c.entry_path(&Key([9; 32])), &p).unwrap();
        assert!(c.read(&K).unwrap_err().to_string().contains("entry holds key"));
    }

    /// An entry of another format (an older build's) is a miss, not a corrupt entry: it
    /// is left in place, and this build's next write of the key replaces it.
    #[test]
    fn another_formats_entry_is_a_quiet_miss() {
        let (_d, c) = store();
        c.write(&K, "Modeler", &[], b"old payload").unwrap();
        let p = c.entry_path(&K);
        let mut bytes = fs::read(&p).unwrap();
        bytes[8..12].copy_from_slice(&(FORMAT - 1).to_le_bytes());
        fs::write(&p, &bytes).unwrap();
        assert!(c.read(&K).unwrap().is_none());
        assert!(p.exists(), "left for the build that wrote it");
        assert!(!c.contains(&K), "and not counted as cached");
        c.write(&K, "Modeler", &[], b"new payload").unwrap();
        assert_eq!(c.read(&K).unwrap().unwrap().payload(), b"new payload");
        assert!(c.contains(&K));
    }

    #[test]
    fn killed_writer_leaves_nothing_valid() {
        // A writer killed mid-write leaves only a partial temporary file: no entry is
        // published, and gc removes the leftover once it is stale.
        let (_d, c) = store();
        let tmp = c.tmp().join(".tmpDEAD");
        fs::write(&tmp, b"PVRGCACH partial").unwrap();
        assert!(c.read(&K).unwrap().is_none());
        let old = SystemTime::now() - Duration::from_secs(7200);
        fs::File::options().write(true).open(&tmp).unwrap().set_modified(old).unwrap();
        c.gc(u64::MAX);
        assert!(!tmp.exists());
    }

    #[test]
    fn gc_removes_least_recently_used_first() {
        let (_d, c) = store();
        let (a, b) = (Key([1; 32]), Key([2; 32]));
        c.write(&a, "T", &[], &[0u8; 1000]).unwrap();
        c.write(&b, "T", &[], &[0u8; 1000]).unwrap();
        let old = SystemTime::now() - Duration::from_secs(100);
        fs::File::options().write(true).open(c.entry_path(&a)).unwrap().set_modified(old).unwrap();
        let size = fs::metadata(c.entry_path(&b)).unwrap().len();
        c.gc(size);
        assert!(!c.contains(&a));
        assert!(c.contains(&b));
        assert_eq!(c.stats().entries, 1);
    }

    /// Writes keep the store within its limit, counting their own bytes between the
    /// listings, and let the oldest entries go first.
    #[test]
    fn writes_keep_the_store_within_its_limit() {
        let d = tempfile::tempdir().unwrap();
        let probe = DiskCache::open(&d.path().join("probe"), u64::MAX).unwrap();
        probe.write(&Key([9; 32]), "T", &[], &[0u8; 1000]).unwrap();
        let entry = fs::metadata(probe.entry_path(&Key([9; 32]))).unwrap().len();
        let c = DiskCache::open(&d.path().join("c"), 2 * entry + entry / 2).unwrap();
        let old = SystemTime::now() - Duration::from_secs(1000);
        for i in 0..5u8 {
            let k = Key([i; 32]);
            c.write(&k, "T", &[], &[0u8; 1000]).unwrap();
            // Each entry older than the next, so collection order is write order.
            let at = old + Duration::from_secs(10 * i as u64);
            fs::File::options().write(true).open(c.entry_path(&k)).unwrap().set_modified(at).unwrap();
            assert!(c.stats().bytes <= 2 * entry + entry / 2, "after write {i}");
        }
        let kept: Vec<u8> = (0..5u8).filter(|&i| c.contains(&Key([i; 32]))).collect();
        assert_eq!(kept, vec![3, 4]);
    }

    /// The bytes the ledger holds.
    fn ledger_bytes(c: &DiskCache) -> u64 {
        Ledger::parse(&fs::read_to_string(c.ledger_path()).unwrap()).unwrap().bytes
    }

    fn set_ledger(c: &DiskCache, bytes: u64, counted: u64) {
        fs::write(c.ledger_path(), Ledger { bytes, counted }.text()).unwrap();
    }

    /// Writers in several processes (here, instances) keep one ledger, equal to a
    /// listing; a fresh ledger is added to, not recounted; a stale, future or unreadable
    /// one is recounted; a clear starts it again.
    #[test]
    fn the_ledger_counts_every_writer() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (DiskCache::open(dir.path(), u64::MAX).unwrap(), DiskCache::open(dir.path(), u64::MAX).unwrap());
        a.write(&Key([1; 32]), "T", &[], &[1u8; 500]).unwrap();
        b.write(&Key([2; 32]), "T", &[], &[2u8; 700]).unwrap();
        a.write(&Key([3; 32]), "T", &[], &[3u8; 900]).unwrap();
        let listed = a.stats().bytes;
        assert_eq!(ledger_bytes(&a), listed);
        let entry = |k: u8| fs::metadata(a.entry_path(&Key([k; 32]))).unwrap().len();
        // Fresh: added to (a listing would give the true total instead).
        set_ledger(&a, 5, unix_now());
        b.write(&Key([4; 32]), "T", &[], &[4u8; 100]).unwrap();
        assert_eq!(ledger_bytes(&a), 5 + entry(4));
        // Counted two hours ago, or an hour ahead, or unreadable: recounted.
        for counted in [unix_now() - 7200, unix_now() + 7200] {
            set_ledger(&a, 5, counted);
            a.write(&Key([5; 32]), "T", &[], &[5u8; 100]).unwrap();
            assert_eq!(ledger_bytes(&a), a.stats().bytes, "counted at {counted}");
        }
        fs::write(a.ledger_path(), "garbage").unwrap();
        a.write(&Key([6; 32]), "T", &[], &[6u8; 100]).unwrap();
        assert_eq!(ledger_bytes(&a), a.stats().bytes);
        a.clear().unwrap();
        assert!(!a.ledger_path().exists());
        b.write(&Key([7; 32]), "T", &[], &[7u8; 100]).unwrap();
        assert_eq!(ledger_bytes(&b), entry(7));
    }

    /// A ledger near the limit makes the next writer collect, whichever process counted
    /// the bytes before it; the collection leaves the ledger at what is left.
    #[test]
    fn another_writers_bytes_bring_a_collection() {
        let dir = tempfile::tempdir().unwrap();
        let a = DiskCache::open(dir.path(), u64::MAX).unwrap();
        a.write(&Key([1; 32]), "T", &[], &[1u8; 1000]).unwrap();
        let entry = a.stats().bytes;
        let old = SystemTime::now() - Duration::from_secs(100);
        fs::File::options().write(true).open(a.entry_path(&Key([1; 32]))).unwrap().set_modified(old).unwrap();
        let b = DiskCache::open(dir.path(), entry + entry / 2).unwrap();
        b.write(&Key([2; 32]), "T", &[], &[2u8; 1000]).unwrap();
        assert!(!b.contains(&Key([1; 32])) && b.contains(&Key([2; 32])), "the older entry goes");
        assert_eq!(ledger_bytes(&b), entry);
        set_ledger(&b, 12345, unix_now());
        b.gc(0);
        assert_eq!((b.stats().entries, ledger_bytes(&b)), (0, 0));
    }
}
