//! Turns engine events into one log line per node, progress bars (indicatif), PVR-style
//! detail with `-v`, or JSON lines with `--json-events`.
//!
//! Events only report: a reader that goes away (`eval --json-events | head`, a closed
//! terminal) stops them, never the evaluation, whose outputs and cache entries are
//! written as if nobody had been listening.

use std::collections::HashMap;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use pvr_engine::{Event, EventSink, Status};
use serde_json::json;

#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Quiet,
    Normal,
    Verbose,
}

pub struct Printer {
    level: Level,
    json: bool,
    multi: MultiProgress,
    bars: Mutex<HashMap<String, ProgressBar>>,
    /// Set when a write to stdout failed: no more JSON lines are written.
    stdout_gone: AtomicBool,
}

impl Printer {
    pub fn new(level: Level, json: bool) -> Self {
        let target =
            if level == Level::Quiet || json { ProgressDrawTarget::hidden() } else { ProgressDrawTarget::stderr() };
        Printer {
            level,
            json,
            multi: MultiProgress::with_draw_target(target),
            bars: Mutex::new(HashMap::new()),
            stdout_gone: AtomicBool::new(false),
        }
    }

    fn line(&self, s: String) {
        if self.multi.is_hidden() {
            say(format_args!("{s}"));
        } else {
            let _ = self.multi.println(s);
        }
    }

    pub fn finish(&self) {
        if let Ok(mut bars) = self.bars.lock() {
            for (_, b) in bars.drain() {
                b.finish_and_clear();
            }
        }
    }

    fn json_event(&self, e: &Event) {
        let v = match e {
            Event::Started { id, node_type } => {
                json!({"event": "started", "node": id, "type": node_type})
            }
            Event::Progress { id, done, total } => {
                json!({"event": "progress", "node": id, "done": done, "total": total})
            }
            Event::Finished { id, node_type, status, summary } => {
                let (s, secs) = status_words(status);
                json!({"event": "finished", "node": id, "type": node_type, "status": s, "seconds": secs, "summary": summary})
            }
            Event::Detail { id, message } => {
                json!({"event": "detail", "node": id, "message": message})
            }
            Event::Warning { id, message } => {
                json!({"event": "warning", "node": id, "message": message})
            }
            Event::Failed { id, node_type, message } => {
                json!({"event": "failed", "node": id, "type": node_type, "message": message})
            }
        };
        if self.stdout_gone.load(Ordering::Relaxed) {
            return;
        }
        // One line in one write, whole, while other threads emit too.
        let mut out = std::io::stdout().lock();
        if writeln!(out, "{v}").and_then(|_| out.flush()).is_err() {
            self.stdout_gone.store(true, Ordering::Relaxed);
        }
    }
}

/// A line on stderr; unlike `eprintln!`, no panic where stderr is closed.
pub fn say(line: std::fmt::Arguments) {
    let _ = writeln!(std::io::stderr(), "{line}");
}

fn status_words(s: &Status) -> (String, Option<f64>) {
    match s {
        Status::Computed { seconds } => ("computed".into(), Some(*seconds)),
        Status::Cached(t) => (format!("cached ({})", t.name()), None),
        Status::Skipped => ("cached (downstream)".into(), None),
    }
}

impl EventSink for Printer {
    fn emit(&self, e: &Event) {
        if self.json {
            return self.json_event(e);
        }
        match e {
            Event::Started { id, node_type } if self.level != Level::Quiet => {
                let bar = self.multi.add(ProgressBar::new(1));
                bar.set_style(
                    ProgressStyle::with_template("{prefix:>14} {bar:30} {percent:>3}% eta {eta}")
                        .unwrap_or_else(|_| ProgressStyle::default_bar()),
                );
                bar.set_prefix(format!("{id} ({node_type})"));
                bar.enable_steady_tick(Duration::from_millis(250));
                if let Ok(mut b) = self.bars.lock() {
                    b.insert(id.clone(), bar);
                }
            }
            Event::Progress { id, done, total } => {
                if let Some(b) = self.bars.lock().ok().and_then(|b| b.get(id).cloned()) {
                    b.set_length(*total);
                    b.set_position(*done);
                }
            }
            Event::Finished { id, node_type, status, summary } => {
                if let Some(b) = self.bars.lock().ok().and_then(|mut b| b.remove(id)) {
                    b.finish_and_clear();
                    self.multi.remove(&b);
                }
                if self.level != Level::Quiet {
                    let s = match status {
                        Status::Computed { seconds } => format!("computed in {seconds:.2} s"),
                        other => status_words(other).0,
                    };
                    let summary = if summary.is_empty() { String::new() } else { format!("  {summary}") };
                    self.line(format!("{id:>14}  {node_type:<28} {s:<22}{summary}"));
                }
            }
            Event::Detail { message, .. } if self.level == Level::Verbose => self.line(format!("[pvr] {message}")),
            Event::Warning { id, message } if self.level != Level::Quiet => match id {
                Some(id) => self.line(format!("warning: node '{id}': {message}")),
                None => self.line(format!("warning: {message}")),
            },
            Event::Failed { id, node_type, message } => {
                if let Some(b) = self.bars.lock().ok().and_then(|mut b| b.remove(id)) {
                    b.finish_and_clear();
                }
                let _ = (node_type, message);
            }
            _ => {}
        }
    }
}
