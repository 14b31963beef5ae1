//! The scheduler: key → plan → evaluate → cache.
//!
//! # Design
//!
//! * **Keys first.** Every node's key is computed up front from its declaration
//!   ([`compute_keys`]): type, implementation version, normalised params (input files
//!   replaced by the hash of their bytes, output paths made absolute), the globals the
//!   node declares it reads, and its inputs' keys in port order. Node ids and file order
//!   are not part of any key (`renaming_a_node_changes_no_key`). Each node also gets an
//!   unlit key (lighting-only params left out); lighting-invariant node types are cached
//!   under it ([`crate::sub_result`]).
//! * **Demand-driven resolution.** Starting from the targets (every sink, or `--node`),
//!   a node found in memory or on disk is taken from there and its inputs are not even
//!   visited; only nodes that must be computed pull in their inputs. A disk entry that
//!   fails verification or decoding is reported, deleted, and the node is computed
//!   instead (`corrupt_entry_is_recomputed`). A sink is cached when its record is and its
//!   files still hold the recorded bytes.
//! * **Parallel, deadlock-free execution.** Nodes to compute run in a rayon scope with
//!   dependency counting: a node is spawned when its last input finishes, so no task ever
//!   blocks waiting for another, and heavy nodes can use rayon inside. Results do not
//!   depend on scheduling: every node is a pure function of its inputs.
//! * **Disk writes off the critical path.** A computed node's entry, and each
//!   sub-result it stores, goes to one writer thread, and its users are spawned at once; `run_computes` joins the writer, so every
//!   entry is on disk when evaluation returns (`evaluation_returns_with_every_entry_written`).
//! * **Cancellation.** Ctrl-C sets a flag that long loops poll; a cancelled node returns
//!   an error, nothing further is spawned, and nothing partial is stored (cache entries and
//!   sink outputs are written by rename).

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Instant;

use serde_json::{json, Map, Value as J};

use crate::cache::{DiskCache, MemoryCache};
use crate::codec::{Decoder, Encoder};
use crate::data::{downcast, value_addr, FileRecord, Value};
use crate::error::{Diagnostic, NodeError};
use crate::events::{Event, EventSink, Status, Tier};
use crate::key::{canonical_json, hash_file, Key};
use crate::node::ComputeCtx;
use crate::param::ParamKind;
use crate::registry::Registry;
use crate::sub_result::{DecodeFn, SubStore, Unlit};
use crate::validate::ValidGraph;

pub struct EngineOptions {
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// Memory-cache budget in bytes; also the allocation limit nodes are checked against.
    pub memory_limit: u64,
    /// Disk cache folder; `None` disables the disk tier (`--no-cache`).
    pub cache_dir: Option<PathBuf>,
    pub disk_limit: u64,
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions { threads: 0, memory_limit: default_memory_limit(), cache_dir: None, disk_limit: 20 << 30 }
    }
}

/// A quarter of physical memory (from /proc/meminfo), or 4 GiB if unknown.
pub fn default_memory_limit() -> u64 {
    let kb = std::fs::read_to_string("/proc/meminfo").ok().and_then(|s| {
        s.lines()
            .find(|l| l.starts_with("MemTotal:"))
            .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse::<u64>().ok()))
    });
    kb.map(|k| k * 1024 / 4).unwrap_or(4 << 30)
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("node '{id}' ({node_type}) failed: {message}")]
    Node { id: String, node_type: String, message: String },
    #[error("cancelled")]
    Cancelled,
    #[error("{}", .0.iter().map(|d| d.to_string()).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<Diagnostic>),
}

/// What `plan` found for one node.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanStatus {
    Cached(Tier),
    Compute { reason: String },
    Skipped,
}

#[derive(Debug, Clone)]
pub struct PlanEntry {
    pub id: String,
    pub node_type: String,
    pub key: Key,
    pub status: PlanStatus,
}

pub struct Plan {
    /// In topological order.
    pub entries: Vec<PlanEntry>,
}

impl Plan {
    pub fn status(&self, id: &str) -> Option<&PlanStatus> {
        self.entries.iter().find(|e| e.id == id).map(|e| &e.status)
    }
    pub fn computed_ids(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .entries
            .iter()
            .filter(|e| matches!(e.status, PlanStatus::Compute { .. }))
            .map(|e| e.id.clone())
            .collect();
        v.sort();
        v
    }
}

pub struct EvalReport {
    /// Final status per node id, in topological order.
    pub statuses: Vec<(String, Status)>,
    /// Values of the targets.
    pub outputs: HashMap<String, Value>,
}

pub struct Engine {
    registry: Registry,
    memory: MemoryCache,
    disk: Option<DiskCache>,
    events: Arc<dyn EventSink>,
    cancel: Arc<AtomicBool>,
    pool: rayon::ThreadPool,
    memory_limit: u64,
}

impl Engine {
    pub fn new(registry: Registry, opts: EngineOptions, events: Arc<dyn EventSink>) -> Result<Engine, String> {
        let disk = match &opts.cache_dir {
            Some(d) => Some(DiskCache::open(d, opts.disk_limit).map_err(|e| e.to_string())?),
            None => None,
        };
        let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.threads).build().map_err(|e| e.to_string())?;
        Ok(Engine {
            registry,
            memory: MemoryCache::new(opts.memory_limit.min(usize::MAX as u64) as usize),
            disk,
            events,
            cancel: Arc::new(AtomicBool::new(false)),
            pool,
            memory_limit: opts.memory_limit,
        })
    }

    pub fn registry(&self) -> &Registry {
        &self.registry
    }
    pub fn disk(&self) -> Option<&DiskCache> {
        self.disk.as_ref()
    }
    pub fn memory(&self) -> &MemoryCache {
        &self.memory
    }
    /// The flag Ctrl-C sets.
    pub fn cancel_flag(&self) -> Arc<AtomicBool> {
        self.cancel.clone()
    }

    /// The nodes to evaluate (`ids`, else every sink), where no two of them and their
    /// inputs write one file (`outputs`).
    fn targets(vg: &ValidGraph, ids: &[String]) -> Result<Vec<usize>, EvalError> {
        let targets = Self::named(vg, ids)?;
        let errs = crate::outputs::check_one_writer_each(vg, &targets);
        if errs.is_empty() {
            Ok(targets)
        } else {
            Err(EvalError::Invalid(errs))
        }
    }

    fn named(vg: &ValidGraph, ids: &[String]) -> Result<Vec<usize>, EvalError> {
        if ids.is_empty() {
            return Ok(vg.sinks());
        }
        ids.iter()
            .map(|id| {
                vg.index.get(id).copied().ok_or_else(|| {
                    let hint = crate::param::suggest(id, vg.index.keys().map(String::as_str))
                        .map(|s| format!(" (did you mean '{s}'?)"))
                        .unwrap_or_default();
                    EvalError::Invalid(vec![Diagnostic::new(
                        None,
                        format!("--node {id}"),
                        format!("no node '{id}'{hint}"),
                    )])
                })
            })
            .collect()
    }

    /// Says, without computing, what `evaluate` would do for each node.
    pub fn plan(&self, vg: &ValidGraph, target_ids: &[String]) -> Result<Plan, EvalError> {
        let keys = compute_all_keys(vg).map_err(EvalError::Invalid)?.cache;
        let targets = Self::targets(vg, target_ids)?;
        let previous = self.load_run_record(vg);
        let mut status: Vec<Option<PlanStatus>> = vec![None; vg.nodes.len()];
        let mut stack = targets;
        while let Some(i) = stack.pop() {
            if status[i].is_some() {
                continue;
            }
            let s = self.probe(vg, i, &keys[i]);
            if s.is_none() {
                stack.extend(vg.nodes[i].inputs.iter().flatten().copied());
            }
            status[i] = Some(
                s.unwrap_or_else(|| PlanStatus::Compute { reason: change_reason(vg, i, &keys, previous.as_ref()) }),
            );
        }
        let seeds = (0..status.len()).filter(|&i| status[i] == Some(PlanStatus::Cached(Tier::Disk))).collect();
        for j in self.referenced(&keys, seeds, |j| status[j].is_none()) {
            status[j] = Some(PlanStatus::Cached(Tier::Disk));
        }
        let entries = vg
            .order
            .iter()
            .map(|&i| PlanEntry {
                id: vg.nodes[i].id.clone(),
                node_type: vg.nodes[i].decl.type_name.to_string(),
                key: keys[i],
                status: status[i].clone().unwrap_or(PlanStatus::Skipped),
            })
            .collect();
        Ok(Plan { entries })
    }

    /// Nodes whose values the disk entries of `seeds` hold by reference (a volume's
    /// buffer): they are loaded with those entries, so they count as cached on disk.
    /// Only nodes for which `open(i)` holds are returned.
    fn referenced(&self, keys: &[Key], seeds: Vec<usize>, open: impl Fn(usize) -> bool) -> Vec<usize> {
        let Some(cache) = &self.disk else {
            return Vec::new();
        };
        let by_key: HashMap<Key, usize> = keys.iter().enumerate().map(|(i, k)| (*k, i)).collect();
        let (mut out, mut stack) = (Vec::new(), seeds);
        while let Some(i) = stack.pop() {
            for r in cache.refs(&keys[i]).unwrap_or_default() {
                if let Some(&j) = by_key.get(&r) {
                    if open(j) && !out.contains(&j) {
                        out.push(j);
                        stack.push(j);
                    }
                }
            }
        }
        out
    }

    /// Where a node's value would come from without computing it (None: compute).
    fn probe(&self, vg: &ValidGraph, i: usize, key: &Key) -> Option<PlanStatus> {
        if self.memory.contains(key) {
            return Some(PlanStatus::Cached(Tier::Memory));
        }
        let disk = self.disk.as_ref()?;
        let n = &vg.nodes[i];
        if !n.decl.disk_cache || !disk.contains(key) {
            return None;
        }
        if n.decl.sink {
            let entry = disk.read(key).ok()??;
            let rec = FileRecord::decode(&mut Decoder::new(entry.payload(), Vec::new())).ok()?;
            if !rec.is_current() {
                return None;
            }
        }
        Some(PlanStatus::Cached(Tier::Disk))
    }

    /// Evaluates the targets (every sink when `target_ids` is empty).
    pub fn evaluate(&self, vg: &ValidGraph, target_ids: &[String]) -> Result<EvalReport, EvalError> {
        self.cancel.store(false, Ordering::Relaxed);
        let all_keys = compute_all_keys(vg).map_err(EvalError::Invalid)?;
        let keys = &all_keys.cache;
        let targets = Self::targets(vg, target_ids)?;
        let n = vg.nodes.len();
        let mut values: Vec<Option<Value>> = vec![None; n];
        let mut statuses: Vec<Option<Status>> = vec![None; n];
        let mut compute = vec![false; n];
        let mut stack = targets.clone();
        while let Some(i) = stack.pop() {
            if values[i].is_some() || compute[i] {
                continue;
            }
            match self.lookup(vg, i, &keys[i]) {
                Some((v, tier)) => {
                    values[i] = Some(v.clone());
                    statuses[i] = Some(Status::Cached(tier));
                    self.finished(vg, i, Status::Cached(tier), &v);
                }
                None => {
                    compute[i] = true;
                    stack.extend(vg.nodes[i].inputs.iter().flatten().copied());
                }
            }
        }
        let seeds = (0..n).filter(|&i| statuses[i] == Some(Status::Cached(Tier::Disk))).collect();
        for j in self.referenced(keys, seeds, |j| statuses[j].is_none() && !compute[j]) {
            if let Some(v) = self.memory.get(&keys[j]) {
                statuses[j] = Some(Status::Cached(Tier::Disk));
                self.finished(vg, j, Status::Cached(Tier::Disk), &v);
            }
        }
        let computed = self.pool.install(|| self.run_computes(vg, &all_keys, &compute, values))?;
        let mut outputs = HashMap::new();
        for &t in &targets {
            if let Some(v) = &computed.0[t] {
                outputs.insert(vg.nodes[t].id.clone(), v.clone());
            }
        }
        for (i, s) in computed.1.into_iter().enumerate() {
            if s.is_some() {
                statuses[i] = s;
            }
        }
        let mut report = Vec::new();
        for &i in &vg.order {
            let s = statuses[i].clone().unwrap_or(Status::Skipped);
            if s == Status::Skipped {
                self.events.emit(&Event::Finished {
                    id: vg.nodes[i].id.clone(),
                    node_type: vg.nodes[i].decl.type_name.into(),
                    status: Status::Skipped,
                    summary: String::new(),
                });
            }
            report.push((vg.nodes[i].id.clone(), s));
        }
        self.save_run_record(vg, keys);
        Ok(EvalReport { statuses: report, outputs })
    }

    fn finished(&self, vg: &ValidGraph, i: usize, status: Status, v: &Value) {
        self.events.emit(&Event::Finished {
            id: vg.nodes[i].id.clone(),
            node_type: vg.nodes[i].decl.type_name.into(),
            status,
            summary: v.summary(),
        });
    }

    /// A node's value from memory or disk, if present and valid.
    fn lookup(&self, vg: &ValidGraph, i: usize, key: &Key) -> Option<(Value, Tier)> {
        if let Some(v) = self.memory.get(key) {
            if !vg.nodes[i].decl.sink || downcast::<FileRecord>(&v).is_some_and(|r| r.is_current()) {
                return Some((v, Tier::Memory));
            }
            return None;
        }
        if !vg.nodes[i].decl.disk_cache {
            return None;
        }
        let v = self.load_key(key, Some(&vg.nodes[i].id), 0, None)?;
        if vg.nodes[i].decl.sink && !downcast::<FileRecord>(&v).is_some_and(|r| r.is_current()) {
            return None;
        }
        Some((v, Tier::Disk))
    }

    /// Loads and decodes a disk entry (and the entries it references), with `decode` in
    /// place of its node type's decoder if given.
    fn load_key(&self, key: &Key, id: Option<&str>, depth: usize, decode: Option<&DecodeFn>) -> Option<Value> {
        if let Some(v) = self.memory.get(key) {
            return Some(v);
        }
        let disk = self.disk.as_ref()?;
        let warn = |m: String| self.events.emit(&Event::Warning { id: id.map(str::to_string), message: m });
        let entry = match disk.read(key) {
            Ok(Some(e)) => e,
            Ok(None) => return None,
            Err(e) => {
                warn(format!("{e}; deleted, will recompute"));
                return None;
            }
        };
        if depth > 16 {
            return None;
        }
        let refs: Option<Vec<Value>> = entry.refs.iter().map(|k| self.load_key(k, id, depth + 1, None)).collect();
        let refs = refs?;
        let mut dec = Decoder::new(entry.payload(), refs);
        let decoded = if entry.node_type == FILE_RECORD {
            FileRecord::decode(&mut dec).map(|r| Arc::new(r) as Value)
        } else if let Some(decode) = decode {
            decode(&mut dec)
        } else {
            match self.registry.get(&entry.node_type) {
                Some(e) => e.node.decode(&mut dec),
                None => Err(format!("unknown node type '{}'", entry.node_type)),
            }
        };
        match decoded.and_then(|v| dec.finish().map(|_| v)) {
            Ok(v) => {
                self.memory.insert(*key, v.clone());
                Some(v)
            }
            Err(m) => {
                warn(format!("corrupt cache entry {}: {m}; deleted, will recompute", disk.entry_path(key).display()));
                disk.remove(key);
                None
            }
        }
    }

    #[allow(clippy::type_complexity)]
    fn run_computes(
        &self,
        vg: &ValidGraph,
        keys: &NodeKeys,
        compute: &[bool],
        values: Vec<Option<Value>>,
    ) -> Result<(Vec<Option<Value>>, Vec<Option<Status>>), EvalError> {
        let n = vg.nodes.len();
        let pending: Vec<AtomicUsize> = (0..n)
            .map(|i| {
                let mut deps: Vec<usize> =
                    vg.nodes[i].inputs.iter().flatten().copied().filter(|&d| compute[d]).collect();
                deps.sort();
                deps.dedup();
                AtomicUsize::new(deps.len())
            })
            .collect();
        let mut users: Vec<Vec<usize>> = vec![Vec::new(); n];
        for i in (0..n).filter(|&i| compute[i]) {
            let mut deps: Vec<usize> = vg.nodes[i].inputs.iter().flatten().copied().filter(|&d| compute[d]).collect();
            deps.sort();
            deps.dedup();
            for d in deps {
                users[d].push(i);
            }
        }
        // Disk entries are written by one writer thread while the graph goes on: a node's
        // users start as soon as its value is in memory, not after its entry is on disk.
        // The scope joins the writer, so every entry is written when evaluation returns.
        let shared = std::thread::scope(|ts| {
            let (tx, rx) = mpsc::channel::<StoreJob>();
            if let Some(disk) = &self.disk {
                ts.spawn(move || rx.into_iter().for_each(|job| self.write_entry(disk, &job)));
            }
            let mut shared = Shared {
                values: Mutex::new(values),
                statuses: Mutex::new(vec![None; n]),
                error: Mutex::new(None),
                abort: AtomicBool::new(false),
                pending,
                users,
                stores: self.disk.is_some().then_some(tx),
            };
            rayon::scope(|s| {
                for i in (0..n).filter(|&i| compute[i] && shared.pending[i].load(Ordering::SeqCst) == 0) {
                    let shared = &shared;
                    s.spawn(move |s| self.run_node(s, vg, keys, i, shared));
                }
            });
            // No more jobs: the writer ends once it has written those queued.
            shared.stores = None;
            shared
        });
        if let Some(e) = shared.error.into_inner().unwrap_or_else(|p| p.into_inner()) {
            return Err(e);
        }
        Ok((
            shared.values.into_inner().unwrap_or_else(|p| p.into_inner()),
            shared.statuses.into_inner().unwrap_or_else(|p| p.into_inner()),
        ))
    }

    fn run_node<'s>(
        &'s self,
        scope: &rayon::Scope<'s>,
        vg: &'s ValidGraph,
        keys: &'s NodeKeys,
        i: usize,
        shared: &'s Shared,
    ) {
        if shared.abort.load(Ordering::SeqCst) {
            return;
        }
        match self.compute_node(vg, keys, i, shared) {
            Ok((v, status)) => {
                lock(&shared.values)[i] = Some(v);
                lock(&shared.statuses)[i] = Some(status);
                for &u in &shared.users[i] {
                    if shared.pending[u].fetch_sub(1, Ordering::SeqCst) == 1 {
                        scope.spawn(move |s| self.run_node(s, vg, keys, u, shared));
                    }
                }
            }
            Err(e) => {
                shared.abort.store(true, Ordering::SeqCst);
                let mut slot = lock(&shared.error);
                if slot.is_none() || matches!(*slot, Some(EvalError::Cancelled)) {
                    *slot = Some(e);
                }
            }
        }
    }

    fn compute_node(
        &self,
        vg: &ValidGraph,
        all_keys: &NodeKeys,
        i: usize,
        shared: &Shared,
    ) -> Result<(Value, Status), EvalError> {
        let node = &vg.nodes[i];
        let keys = &all_keys.cache;
        let inputs: Vec<Vec<Value>> = {
            let values = lock(&shared.values);
            node.inputs.iter().map(|port| port.iter().filter_map(|&d| values[d].clone()).collect()).collect()
        };
        let store = SubResults {
            engine: self,
            node_type: node.decl.type_name,
            id: &node.id,
            stores: shared.stores.as_ref().filter(|_| node.decl.disk_cache),
        };
        let unlit = Unlit {
            base: all_keys.unlit_base[i],
            inputs: node.inputs.iter().map(|port| port.iter().map(|&d| all_keys.unlit[d]).collect()).collect(),
            store: &store,
        };
        let ctx = ComputeCtx {
            node_id: &node.id,
            params: &node.params,
            inputs,
            port_names: node.decl.inputs.iter().map(|p| p.name).collect(),
            globals: &vg.globals,
            memory_limit: self.memory_limit,
            cancel: self.cancel.clone(),
            events: self.events.as_ref(),
            unlit: Some(unlit),
        };
        self.events.emit(&Event::Started { id: node.id.clone(), node_type: node.decl.type_name.into() });
        let start = Instant::now();
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| node.node.compute(&ctx)))
            .unwrap_or_else(|p| Err(NodeError::msg(format!("internal error: {}", panic_text(&p)))));
        let fail = |message: String| {
            self.events.emit(&Event::Failed {
                id: node.id.clone(),
                node_type: node.decl.type_name.into(),
                message: message.clone(),
            });
            EvalError::Node { id: node.id.clone(), node_type: node.decl.type_name.into(), message }
        };
        let value = match result {
            Ok(v) => v,
            Err(NodeError::Cancelled) => return Err(EvalError::Cancelled),
            Err(e) => return Err(fail(e.to_string())),
        };
        let seconds = start.elapsed().as_secs_f64();
        self.memory.insert(keys[i], value.clone());
        if let (true, Some(stores)) = (node.decl.disk_cache, &shared.stores) {
            // A send fails only once the writer is gone, which it is not while nodes run.
            let _ = stores.send(self.store_job(vg, keys, i, &ctx, &value));
        }
        let status = Status::Computed { seconds };
        self.finished(vg, i, status.clone(), &value);
        Ok((value, status))
    }

    /// What writing node i's value to disk takes: its key, type, id, the keys its
    /// references to inputs stand for, and the value.
    fn store_job(&self, vg: &ValidGraph, keys: &[Key], i: usize, ctx: &ComputeCtx, value: &Value) -> StoreJob {
        let node = &vg.nodes[i];
        let addrs: Vec<(usize, Key)> = node
            .inputs
            .iter()
            .zip(&ctx.inputs)
            .flat_map(|(ids, vals)| ids.iter().zip(vals).map(|(&d, v)| (value_addr(v), keys[d])))
            .collect();
        let ty = if node.decl.sink { FILE_RECORD } else { node.decl.type_name };
        StoreJob { key: keys[i], ty, id: node.id.clone(), addrs, value: value.clone() }
    }

    /// Encodes the job's value (its references to inputs as `addrs` gives them) and
    /// writes it to disk under its key; a value that cannot be encoded is simply not
    /// written, and a failed write is a warning naming the node.
    fn write_entry(&self, disk: &DiskCache, job: &StoreJob) {
        // size_bytes is an estimate: 1/16 more covers headers without a regrowth.
        let size = job.value.size_bytes().min(1 << 32);
        let mut enc = Encoder::new(&job.addrs, size + size / 16 + 4096);
        if !job.value.encode(&mut enc) || enc.failed {
            return;
        }
        if let Err(e) = disk.write(&job.key, job.ty, &enc.refs, &enc.bytes) {
            self.events.emit(&Event::Warning {
                id: Some(job.id.clone()),
                message: format!("could not write cache entry: {e}"),
            });
        }
    }

    fn run_record_path(&self, vg: &ValidGraph) -> Option<PathBuf> {
        let disk = self.disk.as_ref()?;
        let file = vg.file.as_ref()?;
        let h = blake3::hash(file.to_string_lossy().as_bytes()).to_hex();
        Some(disk.runs_dir().join(format!("{}.json", &h[..32])))
    }

    fn load_run_record(&self, vg: &ValidGraph) -> Option<Map<String, J>> {
        let text = std::fs::read_to_string(self.run_record_path(vg)?).ok()?;
        serde_json::from_str::<J>(&text).ok()?.as_object().cloned()
    }

    /// Remembers what each node id was evaluated with, so `plan` can say what changed.
    fn save_run_record(&self, vg: &ValidGraph, keys: &[Key]) {
        let Some(path) = self.run_record_path(vg) else {
            return;
        };
        let mut rec = Map::new();
        for (i, node) in vg.nodes.iter().enumerate() {
            let inputs: Map<String, J> = node
                .decl
                .inputs
                .iter()
                .zip(&node.inputs)
                .map(|(p, ids)| (p.name.to_string(), json!(ids.iter().map(|&d| keys[d].hex()).collect::<Vec<_>>())))
                .collect();
            let globals: Map<String, J> =
                node.decl.globals.iter().map(|g| (g.to_string(), json!(vg.globals.get(g)))).collect();
            rec.insert(
                node.id.clone(),
                json!({"type": node.decl.type_name, "key": keys[i].hex(), "params": J::Object(node.params.values.clone()),
                       "inputs": inputs, "globals": globals}),
            );
        }
        if let Some(dir) = path.parent() {
            let _ = std::fs::create_dir_all(dir);
            if let Ok(mut tmp) = tempfile::NamedTempFile::new_in(dir) {
                use std::io::Write;
                if tmp.write_all(J::Object(rec).to_string().as_bytes()).is_ok() {
                    let _ = tmp.persist(&path);
                }
            }
        }
    }
}

const FILE_RECORD: &str = "(file record)";

struct Shared {
    values: Mutex<Vec<Option<Value>>>,
    statuses: Mutex<Vec<Option<Status>>>,
    error: Mutex<Option<EvalError>>,
    abort: AtomicBool,
    pending: Vec<AtomicUsize>,
    users: Vec<Vec<usize>>,
    /// The disk writer's queue (none without a disk cache).
    stores: Option<mpsc::Sender<StoreJob>>,
}

/// A computed value (a node's output or a sub-result) on its way to the disk cache.
struct StoreJob {
    key: Key,
    ty: &'static str,
    id: String,
    addrs: Vec<(usize, Key)>,
    value: Value,
}

/// Sub-results of one computing node: in the memory tier, and on disk (through the disk
/// writer, as node outputs go) when the node type's outputs go there; decoded as the
/// node's outputs are.
struct SubResults<'e> {
    engine: &'e Engine,
    node_type: &'static str,
    id: &'e str,
    /// The disk writer's queue, for node types cached on disk.
    stores: Option<&'e mpsc::Sender<StoreJob>>,
}

impl SubStore for SubResults<'_> {
    fn get(&self, key: &Key, decode: Option<&DecodeFn>) -> Option<Value> {
        if self.stores.is_some() {
            self.engine.load_key(key, Some(self.id), 0, decode)
        } else {
            self.engine.memory.get(key)
        }
    }

    fn put(&self, key: &Key, value: &Value) {
        self.engine.memory.insert(*key, value.clone());
        if let Some(stores) = self.stores {
            let job = StoreJob {
                key: *key,
                ty: self.node_type,
                id: self.id.to_string(),
                addrs: vec![],
                value: value.clone(),
            };
            // A send fails only once the writer is gone, which it is not while nodes run.
            let _ = stores.send(job);
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default()
}

/// Why a node must be computed, compared with the last evaluation of the same node id.
fn change_reason(vg: &ValidGraph, i: usize, keys: &[Key], previous: Option<&Map<String, J>>) -> String {
    let node = &vg.nodes[i];
    let Some(prev) = previous.and_then(|p| p.get(&node.id)).and_then(J::as_object) else {
        return "no previous evaluation of this node".into();
    };
    if prev.get("key").and_then(J::as_str) == Some(keys[i].hex().as_str()) {
        return if node.decl.disk_cache {
            "unchanged, but not in the cache"
        } else {
            "unchanged (kept in memory only)"
        }
        .into();
    }
    if prev.get("type").and_then(J::as_str) != Some(node.decl.type_name) {
        return "node type changed".into();
    }
    let mut why = Vec::new();
    let empty = Map::new();
    let pp = prev.get("params").and_then(J::as_object).unwrap_or(&empty);
    let mut names: Vec<&String> = pp.keys().chain(node.params.values.keys()).collect();
    names.sort();
    names.dedup();
    for name in names {
        if pp.get(name.as_str()) != node.params.values.get(name.as_str()) {
            why.push(format!("param {name}"));
        }
    }
    let pi = prev.get("inputs").and_then(J::as_object).unwrap_or(&empty);
    for (p, ids) in node.decl.inputs.iter().zip(&node.inputs) {
        let now = json!(ids.iter().map(|&d| keys[d].hex()).collect::<Vec<_>>());
        if pi.get(p.name) != Some(&now) {
            why.push(format!("input {}", p.name));
        }
    }
    let pg = prev.get("globals").and_then(J::as_object).unwrap_or(&empty);
    for g in node.decl.globals {
        if pg.get(*g) != Some(&json!(vg.globals.get(g))) {
            why.push(format!("global {g}"));
        }
    }
    if why.is_empty() {
        "implementation version or file contents changed".into()
    } else {
        format!("changed: {}", why.join(", "))
    }
}

/// Content-hash keys of every node (SPEC §3), in node index order.
pub fn compute_keys(vg: &ValidGraph) -> Result<Vec<Key>, Vec<Diagnostic>> {
    compute_all_keys(vg).map(|k| k.key)
}

/// Every node's key and its unlit identity (see [`crate::sub_result`]).
pub struct NodeKeys {
    pub key: Vec<Key>,
    /// The key with lighting-only params left out, over the inputs' unlit keys.
    pub unlit: Vec<Key>,
    /// Type, version, unlit params and globals: what sub-keys start from.
    pub unlit_base: Vec<Key>,
    /// Where the node's output is cached: its unlit key for lighting-invariant node
    /// types, else its key.
    pub cache: Vec<Key>,
}

pub fn compute_all_keys(vg: &ValidGraph) -> Result<NodeKeys, Vec<Diagnostic>> {
    let n = vg.nodes.len();
    let zero = vec![Key([0; 32]); n];
    let mut keys = NodeKeys { key: zero.clone(), unlit: zero.clone(), unlit_base: zero.clone(), cache: zero };
    let mut errs = Vec::new();
    for &i in &vg.order {
        let node = &vg.nodes[i];
        let Some(params) = hashed_params(node, &mut errs) else { continue };
        let text = |lit: bool| {
            let mut text = String::new();
            let kept = params.iter().filter(|(name, _)| lit || !is_lighting(node, name));
            canonical_json(&J::Object(kept.map(|(k, v)| (k.clone(), v.clone())).collect()), &mut text);
            text
        };
        let [key, unlit_base] =
            [(b"pvr-graph key v1\0".as_slice(), true), (b"pvr-graph unlit v1\0", false)].map(|(domain, lit)| {
                let mut h = blake3::Hasher::new();
                h.update(domain);
                h.update(node.decl.type_name.as_bytes());
                h.update(&node.decl.version.to_le_bytes());
                h.update(b"\0params\0");
                h.update(text(lit).as_bytes());
                for g in node.decl.globals {
                    h.update(format!("\0global {g}={:?}", vg.globals.get(g)).as_bytes());
                }
                h
            });
        keys.unlit_base[i] = Key(*unlit_base.clone().finalize().as_bytes());
        keys.key[i] = with_inputs(key, node, &keys.key);
        keys.unlit[i] = with_inputs(unlit_base, node, &keys.unlit);
        keys.cache[i] = if node.node.lighting_invariant() { keys.unlit[i] } else { keys.key[i] };
    }
    if errs.is_empty() {
        Ok(keys)
    } else {
        Err(errs)
    }
}

fn is_lighting(node: &crate::validate::VNode, name: &str) -> bool {
    node.decl.params.iter().any(|p| p.name == name && p.lighting)
}

/// Adds the inputs' keys, in port order, and finishes the hash.
fn with_inputs(mut h: blake3::Hasher, node: &crate::validate::VNode, keys: &[Key]) -> Key {
    for (port, ids) in node.decl.inputs.iter().zip(&node.inputs) {
        h.update(format!("\0port {}:{}", port.name, ids.len()).as_bytes());
        for &d in ids {
            h.update(&keys[d].0);
        }
    }
    Key(*h.finalize().as_bytes())
}

/// A node's params as they are hashed: input files by the hash of their bytes, output
/// paths made absolute. `None` (with a diagnostic) when an input file cannot be read.
fn hashed_params(node: &crate::validate::VNode, errs: &mut Vec<Diagnostic>) -> Option<BTreeMap<String, J>> {
    let mut params: BTreeMap<String, J> = BTreeMap::new();
    let mut ok = true;
    for spec in node.decl.params.iter().filter(|p| !p.resource) {
        let Some(v) = node.params.values.get(spec.name) else {
            continue;
        };
        let hashed = match (&spec.kind, v.as_str()) {
            (ParamKind::InputPath, Some(_)) => {
                let path = node.params.path(spec.name);
                match hash_file(&path) {
                    Ok(sum) => {
                        json!({ "file-blake3": blake3::Hash::from(sum).to_hex().to_string() })
                    }
                    Err(e) => {
                        errs.push(Diagnostic::new(
                            Some(&node.id),
                            format!("nodes.{}.params.{}", node.id, spec.name),
                            format!("cannot read {}: {e}", path.display()),
                        ));
                        ok = false;
                        continue;
                    }
                }
            }
            (ParamKind::OutputPath, Some(_)) => {
                let p = node.params.path(spec.name);
                json!(std::path::absolute(&p).unwrap_or(p).to_string_lossy())
            }
            _ => v.clone(),
        };
        params.insert(spec.name.to_string(), hashed);
    }
    ok.then_some(params)
}
