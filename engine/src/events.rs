//! Evaluation events. The CLI turns them into log lines and progress bars, or JSON lines
//! (`--json-events`); tests collect them.

use std::sync::Mutex;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tier {
    Memory,
    Disk,
}

impl Tier {
    pub fn name(self) -> &'static str {
        match self {
            Tier::Memory => "memory",
            Tier::Disk => "disk",
        }
    }
}

/// How a node's value was obtained.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    Computed {
        seconds: f64,
    },
    Cached(Tier),
    /// Not needed: everything downstream was already cached.
    Skipped,
}

#[derive(Debug, Clone)]
pub enum Event {
    Started {
        id: String,
        node_type: String,
    },
    Progress {
        id: String,
        done: u64,
        total: u64,
    },
    Finished {
        id: String,
        node_type: String,
        status: Status,
        summary: String,
    },
    /// PVR-style detail (bounds, resolution, scene info); shown with `-v`.
    Detail {
        id: String,
        message: String,
    },
    Warning {
        id: Option<String>,
        message: String,
    },
    Failed {
        id: String,
        node_type: String,
        message: String,
    },
}

pub trait EventSink: Send + Sync {
    fn emit(&self, event: &Event);
}

/// Discards everything.
pub struct NullSink;
impl EventSink for NullSink {
    fn emit(&self, _event: &Event) {}
}

/// Keeps every event (for tests and reports).
#[derive(Default)]
pub struct CollectSink(pub Mutex<Vec<Event>>);
impl EventSink for CollectSink {
    fn emit(&self, event: &Event) {
        if let Ok(mut v) = self.0.lock() {
            v.push(event.clone());
        }
    }
}

impl CollectSink {
    pub fn events(&self) -> Vec<Event> {
        self.0.lock().map(|v| v.clone()).unwrap_or_default()
    }
    /// Final status per node id.
    pub fn statuses(&self) -> Vec<(String, Status)> {
        self.events()
            .into_iter()
            .filter_map(|e| match e {
                Event::Finished { id, status, .. } => Some((id, status)),
                _ => None,
            })
            .collect()
    }
}
