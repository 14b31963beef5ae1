//! `pvr-graph`: evaluate, plan, validate and inspect PVR node graphs (SPEC §4).
//!
//! Exit codes: 0 success, 1 evaluation error (the failing node named), 2 invalid graph
//! or usage, 130 cancelled by Ctrl-C.

mod catalogue;
mod report;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::{Args, Parser, Subcommand};
use pvr_engine::cache::DiskCache;
use pvr_engine::scheduler::{EvalError, PlanStatus};
use pvr_engine::validate::apply_set;
use pvr_engine::{Diagnostic, Engine, EngineOptions, GraphDoc, ValidGraph, ValidateOptions};

use report::say;

#[derive(Parser)]
#[command(
    name = "pvr-graph",
    version,
    about = "A production volume renderer built as a node-graph engine (PVR, Wrenninge)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The most worker threads `--threads` takes (Blender's limit too): past it a typo
/// (`--threads 100000`) would spend minutes spawning threads before any work.
const MAX_THREADS: i64 = 1024;

#[derive(Subcommand)]
enum Command {
    /// Evaluate a graph: every sink (WriteImage, ...) or the nodes given with --node.
    Eval {
        graph: PathBuf,
        #[command(flatten)]
        opts: GraphOpts,
        /// Worker threads, at most 1024 (default, or 0: one per core).
        #[arg(long, value_parser = clap::value_parser!(u16).range(..=MAX_THREADS))]
        threads: Option<u16>,
        /// Only errors.
        #[arg(short, long)]
        quiet: bool,
        /// PVR-style detail: bounds, resolution, scene info.
        #[arg(short, long, conflicts_with = "quiet")]
        verbose: bool,
        /// One JSON object per event on stdout.
        #[arg(long)]
        json_events: bool,
    },
    /// Show, without computing, what eval would compute and what comes from the cache.
    Plan {
        graph: PathBuf,
        #[command(flatten)]
        opts: GraphOpts,
    },
    /// Check a graph and report every problem.
    Validate {
        graph: PathBuf,
        #[arg(long = "set", value_name = "ID.PARAM=JSON")]
        set: Vec<String>,
    },
    /// The node catalogue: ports, params, types, defaults, docs.
    Nodes { node_type: Option<String> },
    /// JSON Schema of graph files.
    Schema,
    /// Graphviz of a graph, cached nodes filled.
    Dot {
        graph: PathBuf,
        #[command(flatten)]
        opts: GraphOpts,
    },
    /// Inspect or trim the disk cache.
    Cache {
        #[command(subcommand)]
        action: CacheAction,
        #[arg(long, global = true)]
        cache_dir: Option<PathBuf>,
    },
}

#[derive(Args)]
struct GraphOpts {
    /// Evaluate only what these nodes need (repeatable).
    #[arg(long = "node", value_name = "ID")]
    nodes: Vec<String>,
    /// Override a parameter, exactly as if the file said so (repeatable).
    #[arg(long = "set", value_name = "ID.PARAM=JSON")]
    set: Vec<String>,
    /// Disk cache folder (default: $PVR_CACHE_DIR, $XDG_CACHE_HOME/pvr-graph, ~/.cache/pvr-graph).
    #[arg(long)]
    cache_dir: Option<PathBuf>,
    /// Use no disk cache.
    #[arg(long)]
    no_cache: bool,
    /// Memory budget in bytes (suffixes K, M, G, T); also the largest allocation allowed.
    #[arg(long, value_parser = parse_bytes)]
    memory_limit: Option<u64>,
}

#[derive(Subcommand)]
enum CacheAction {
    /// Entries and bytes, per node type.
    Stats,
    /// Remove stale temporary files and least recently used entries above the limit.
    Gc {
        #[arg(long, value_parser = parse_bytes, default_value = "20G")]
        max_size: u64,
    },
    /// Remove every entry.
    Clear,
}

impl CacheAction {
    fn verb(&self) -> &'static str {
        match self {
            CacheAction::Stats => "show",
            CacheAction::Gc { .. } | CacheAction::Clear => "remove",
        }
    }
}

fn parse_bytes(s: &str) -> Result<u64, String> {
    let s = s.trim();
    let (num, mult) = match s.chars().last().map(|c| c.to_ascii_uppercase()) {
        Some('K') => (&s[..s.len() - 1], 1u64 << 10),
        Some('M') => (&s[..s.len() - 1], 1 << 20),
        Some('G') => (&s[..s.len() - 1], 1 << 30),
        Some('T') => (&s[..s.len() - 1], 1 << 40),
        _ => (s, 1),
    };
    let n: f64 = num.trim().parse().map_err(|_| format!("'{s}' is not a size (e.g. 1073741824, 512M, 4G)"))?;
    if !(n.is_finite() && n >= 0.0) {
        return Err(format!("'{s}' is not a size"));
    }
    Ok((n * mult as f64) as u64)
}

/// glibc's malloc raises its mmap threshold (to up to 32 MB) each time a large block is
/// freed; from then on such blocks come from the heap, which is not given back, so every
/// transient buffer (a cache entry's encoding, a map's rows) stays in the peak. A fixed
/// 8 MB threshold keeps large blocks mapped and returned to the system when freed, while
/// smaller ones are reused from the heap without fresh page faults.
fn fix_malloc_mmap_threshold() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator tunable; called before any threads start.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 8 << 20);
    }
}

/// The commands that only print (everything but `eval`) end quietly when their reader
/// does (`pvr-graph nodes | head`), as Unix tools do. `eval` keeps SIGPIPE ignored (Rust's
/// default), so that a closed pipe never stops a render halfway (see `report`).
fn end_with_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: restores the default action of one signal; called before any threads start.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    fix_malloc_mmap_threshold();
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Eval { .. }) {
        end_with_closed_pipe();
    }
    match run(cli) {
        Ok(code) => code,
        Err(Failure::Invalid(diags)) => {
            for d in &diags {
                say(format_args!("error: {d}"));
            }
            ExitCode::from(2)
        }
        Err(Failure::Usage(m)) => {
            say(format_args!("error: {m}"));
            ExitCode::from(2)
        }
        Err(Failure::Eval(m)) => {
            say(format_args!("error: {m}"));
            ExitCode::from(1)
        }
        Err(Failure::Cancelled) => {
            say(format_args!("cancelled"));
            ExitCode::from(130)
        }
    }
}

enum Failure {
    Invalid(Vec<Diagnostic>),
    Usage(String),
    Eval(String),
    Cancelled,
}

impl From<EvalError> for Failure {
    fn from(e: EvalError) -> Self {
        match e {
            EvalError::Invalid(d) => Failure::Invalid(d),
            EvalError::Cancelled => Failure::Cancelled,
            other => Failure::Eval(other.to_string()),
        }
    }
}

fn load(path: &std::path::Path, set: &[String], memory_limit: u64) -> Result<ValidGraph, Failure> {
    let mut doc = GraphDoc::load(path).map_err(Failure::Invalid)?;
    let mut errs = Vec::new();
    for s in set {
        if let Err(e) = apply_set(&mut doc, s) {
            errs.push(e);
        }
    }
    if !errs.is_empty() {
        return Err(Failure::Invalid(errs));
    }
    pvr_engine::validate(&doc, &pvr_nodes::registry(), &ValidateOptions { memory_limit }).map_err(Failure::Invalid)
}

fn engine(opts: &GraphOpts, threads: usize, events: Arc<dyn pvr_engine::EventSink>) -> Result<Engine, Failure> {
    let cache_dir =
        if opts.no_cache { None } else { Some(opts.cache_dir.clone().unwrap_or_else(DiskCache::default_root)) };
    let mut eo = EngineOptions { threads, cache_dir, ..EngineOptions::default() };
    if let Some(m) = opts.memory_limit {
        eo.memory_limit = m;
    }
    Engine::new(pvr_nodes::registry(), eo, events).map_err(Failure::Usage)
}

fn memory_limit(opts: &GraphOpts) -> u64 {
    opts.memory_limit.unwrap_or_else(pvr_engine::scheduler::default_memory_limit)
}

fn run(cli: Cli) -> Result<ExitCode, Failure> {
    match cli.command {
        Command::Eval { graph, opts, threads, quiet, verbose, json_events } => {
            let vg = load(&graph, &opts.set, memory_limit(&opts))?;
            if opts.nodes.is_empty() && vg.sinks().is_empty() && !quiet {
                say(format_args!(
                    "warning: nothing to evaluate: the graph has no sinks (WriteImage, ...); name nodes with --node"
                ));
            }
            let printer = Arc::new(report::Printer::new(
                if quiet {
                    report::Level::Quiet
                } else if verbose {
                    report::Level::Verbose
                } else {
                    report::Level::Normal
                },
                json_events,
            ));
            let engine = engine(&opts, threads.map_or(0, usize::from), printer.clone())?;
            let flag = engine.cancel_flag();
            let _ = ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::Relaxed));
            let start = std::time::Instant::now();
            let result = engine.evaluate(&vg, &opts.nodes);
            printer.finish();
            // The process ends here, and the OS takes its memory back at once: dropping
            // the memory tier's values (a map's many thousand curves, say) would take
            // tens of milliseconds. Every entry is on disk when evaluate returns.
            std::mem::forget(engine);
            let report = result?;
            if !quiet && !json_events {
                let computed =
                    report.statuses.iter().filter(|(_, s)| matches!(s, pvr_engine::Status::Computed { .. })).count();
                say(format_args!(
                    "done in {:.2} s: {} computed, {} cached",
                    start.elapsed().as_secs_f64(),
                    computed,
                    report.statuses.len() - computed
                ));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Plan { graph, opts } => {
            let vg = load(&graph, &opts.set, memory_limit(&opts))?;
            let engine = engine(&opts, 1, Arc::new(pvr_engine::events::NullSink))?;
            let plan = engine.plan(&vg, &opts.nodes)?;
            let width = plan.entries.iter().map(|e| e.id.len()).max().unwrap_or(0);
            let twidth = plan.entries.iter().map(|e| e.node_type.len()).max().unwrap_or(0);
            for e in &plan.entries {
                let s = match &e.status {
                    PlanStatus::Cached(t) => format!("cached ({})", t.name()),
                    PlanStatus::Compute { reason } => format!("compute  ({reason})"),
                    PlanStatus::Skipped => "cached (downstream)".to_string(),
                };
                println!("{:width$}  {:twidth$}  {}  {s}", e.id, e.node_type, e.key.short());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Validate { graph, set } => {
            let vg = load(&graph, &set, pvr_engine::scheduler::default_memory_limit())?;
            println!("{}: valid, {} nodes, {} sinks", graph.display(), vg.nodes.len(), vg.sinks().len());
            Ok(ExitCode::SUCCESS)
        }
        Command::Nodes { node_type } => {
            catalogue::nodes(node_type.as_deref()).map_err(Failure::Usage).map(|_| ExitCode::SUCCESS)
        }
        Command::Schema => {
            println!("{}", serde_json::to_string_pretty(&catalogue::schema()).unwrap_or_default());
            Ok(ExitCode::SUCCESS)
        }
        Command::Dot { graph, opts } => {
            let vg = load(&graph, &opts.set, memory_limit(&opts))?;
            let engine = engine(&opts, 1, Arc::new(pvr_engine::events::NullSink))?;
            let plan = engine.plan(&vg, &opts.nodes)?;
            print!("{}", catalogue::dot(&vg, &plan));
            Ok(ExitCode::SUCCESS)
        }
        Command::Cache { action, cache_dir } => {
            let root = cache_dir.unwrap_or_else(DiskCache::default_root);
            // Looking at a cache that is not there makes none (no folders left behind).
            if !root.exists() {
                println!("no cache at {}: nothing to {}", root.display(), action.verb());
                return Ok(ExitCode::SUCCESS);
            }
            let cache = DiskCache::open(&root, u64::MAX).map_err(|e| Failure::Usage(e.to_string()))?;
            match action {
                CacheAction::Stats => {
                    let s = cache.stats();
                    println!(
                        "cache {}: {} entries, {:.1} MB, {} temporary files",
                        cache.root().display(),
                        s.entries,
                        s.bytes as f64 / 1e6,
                        s.tmp_files
                    );
                    for (ty, (n, b)) in &s.by_type {
                        println!("  {ty:28} {n:6} entries  {:10.1} MB", *b as f64 / 1e6);
                    }
                }
                CacheAction::Gc { max_size } => {
                    let (n, b) = cache.gc(max_size);
                    println!("removed {n} entries, {:.1} MB", b as f64 / 1e6);
                }
                CacheAction::Clear => {
                    cache.clear().map_err(|e| Failure::Eval(e.to_string()))?;
                    println!("cleared {}", cache.root().display());
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
