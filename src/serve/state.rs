//! What `viewdex serve` holds: the networks (loaded once), the open index
//! (mapped once, swapped whole on reload), and the bounded pool of inference
//! workers with its queue.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, RwLock};
use std::time::SystemTime;

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::camera::GridLookup;
use crate::embed::BackendChoice;
use crate::index::Index;
use crate::pose::estimate::PoseNet;
use crate::rerank::{Framing, Reranker};

/// Grid viewpoints the nearest-viewpoint table is built for; a query asking
/// for more falls back to the lookup's exact scan.
pub const LOOKUP_VIEWPOINTS: usize = 16;

/// Where the depth network for online re-rendering (`rerank`, `refine`)
/// comes from: it is loaded again with every index (a fresh mesh cache,
/// whose keys are rows of that index).
#[derive(Clone, Debug)]
pub struct DepthSource {
    pub path: PathBuf,
    pub backend: BackendChoice,
    pub threads: usize,
    pub framing: Framing,
}

impl DepthSource {
    /// Loads the re-ranker for `pose`, refusing a depth network other than
    /// the one its card pairs it with (their descriptors must share a space).
    pub fn load(&self, pose: &PoseNet) -> Result<Reranker, String> {
        if let Some(p) = &pose.card.paired_depth {
            let have = crate::embed::file_checksum(&self.path)
                .map_err(|e| format!("{}: {e}", self.path.display()))?;
            if have != p.checksum {
                return Err(format!(
                    "{} ({have}) is not the depth network paired with {} ({}, {})",
                    self.path.display(),
                    pose.model.path().display(),
                    p.file,
                    p.checksum
                ));
            }
        }
        let mut r = Reranker::load(&self.path, self.backend, self.threads)
            .map_err(|e| format!("loading {}: {e}", self.path.display()))?;
        r.framing = self.framing;
        Ok(r)
    }
}

/// One open index and everything that belongs to it.
pub struct Loaded {
    pub index: Index,
    pub lookup: GridLookup,
    /// One per pose-network replica; empty without a depth network.
    pub rerankers: Vec<Reranker>,
    /// 1 for the index opened at start, +1 per successful reload.
    pub generation: u64,
    pub opened: SystemTime,
}

impl Loaded {
    /// The re-ranker of worker slot `slot`, if the server has a depth network.
    pub fn reranker(&self, slot: usize) -> Option<&Reranker> {
        (!self.rerankers.is_empty()).then(|| &self.rerankers[slot % self.rerankers.len()])
    }
}

/// The networks and the current index. The networks are `Send + Sync` (ONNX
/// Runtime sessions sit behind a mutex, tract plans are shared immutably), so
/// one copy serves every worker; ONNX Runtime then runs one inference at a
/// time, which is why [`Engine::new`] takes several replicas.
pub struct Engine {
    /// The pose network, one or more copies (worker slot `i` uses `i % len`).
    pose: Vec<PoseNet>,
    depth: Option<DepthSource>,
    index_path: PathBuf,
    current: RwLock<Arc<Loaded>>,
    reloading: Mutex<()>,
}

// Queries run on blocking threads and share all of this.
const _: () = {
    const fn shared<T: Send + Sync>() {}
    shared::<Engine>();
    shared::<Loaded>();
    shared::<PoseNet>();
    shared::<Reranker>();
    shared::<Index>();
};

impl Engine {
    /// `pose`: at least one copy of the pose network, already paired with
    /// `index` (`query::pair_old_card` for older cards); `index` opened from
    /// `index_path`, which reloads open again.
    pub fn new(
        pose: Vec<PoseNet>,
        depth: Option<DepthSource>,
        index: Index,
        index_path: &Path,
    ) -> Result<Engine, String> {
        if pose.is_empty() {
            return Err("no pose network".into());
        }
        let loaded = prepare(&pose, depth.as_ref(), index, 1)?;
        Ok(Engine {
            pose,
            depth,
            index_path: index_path.to_path_buf(),
            current: RwLock::new(Arc::new(loaded)),
            reloading: Mutex::new(()),
        })
    }

    /// The index queries start on now (in-flight ones keep theirs).
    pub fn current(&self) -> Arc<Loaded> {
        self.current
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// The pose network of worker slot `slot`.
    pub fn pose(&self, slot: usize) -> &PoseNet {
        &self.pose[slot % self.pose.len()]
    }

    pub fn replicas(&self) -> usize {
        self.pose.len()
    }

    pub fn depth(&self) -> Option<&DepthSource> {
        self.depth.as_ref()
    }

    pub fn index_path(&self) -> &Path {
        &self.index_path
    }

    /// Opens the index at its path again and swaps it in whole; refuses, and
    /// keeps serving the old one, if it does not open, is not paired with the
    /// networks, or its re-rankers do not load. Reloads run one at a time.
    /// Blocking (opening checks every file; the lookup table takes a moment).
    pub fn reload(&self) -> Result<Arc<Loaded>, String> {
        let _one = self.reloading.lock().unwrap_or_else(|p| p.into_inner());
        let generation = self.current().generation + 1;
        let index = Index::open(&self.index_path)
            .map_err(|e| format!("opening {}: {e}", self.index_path.display()))?;
        let loaded = Arc::new(prepare(&self.pose, self.depth.as_ref(), index, generation)?);
        *self.current.write().unwrap_or_else(|p| p.into_inner()) = loaded.clone();
        Ok(loaded)
    }
}

fn prepare(
    pose: &[PoseNet],
    depth: Option<&DepthSource>,
    index: Index,
    generation: u64,
) -> Result<Loaded, String> {
    crate::query::check_pairing(&pose[0], &index).map_err(|e| e.to_string())?;
    let lookup = GridLookup::new(&index.manifest.params.grid, LOOKUP_VIEWPOINTS)
        .map_err(|e| format!("{}: pose grid: {e}", index.dir.display()))?;
    let mut rerankers = Vec::new();
    if let Some(d) = depth {
        for p in pose {
            let r = d.load(p)?;
            r.check_index(&index).map_err(|e| e.to_string())?;
            rerankers.push(r);
        }
    }
    Ok(Loaded {
        index,
        lookup,
        rerankers,
        generation,
        opened: SystemTime::now(),
    })
}

/// The bounded pool: `workers` run at once, `queue` more wait, and a
/// request beyond those is turned away at once (503) rather than waiting.
pub struct Pool {
    admit: Arc<Semaphore>,
    run: Arc<Semaphore>,
    free: Arc<Mutex<Vec<usize>>>,
    pub workers: usize,
    pub queue: usize,
}

/// A request's place in the pool: held from admission to its answer.
pub struct Admitted(#[allow(dead_code)] OwnedSemaphorePermit);

/// A worker's turn: the run permit and the slot, given back when dropped.
pub struct Turn {
    free: Arc<Mutex<Vec<usize>>>,
    pub slot: usize,
    _permit: OwnedSemaphorePermit,
}

impl Drop for Turn {
    fn drop(&mut self) {
        self.free
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(self.slot);
    }
}

impl Pool {
    pub fn new(workers: usize, queue: usize) -> Pool {
        let workers = workers.max(1);
        Pool {
            admit: Arc::new(Semaphore::new(workers + queue)),
            run: Arc::new(Semaphore::new(workers)),
            free: Arc::new(Mutex::new((0..workers).rev().collect())),
            workers,
            queue,
        }
    }

    /// Requests admitted and not yet answered (waiting or running).
    pub fn in_flight(&self) -> usize {
        self.workers + self.queue - self.admit.available_permits()
    }

    /// Requests running on a worker.
    pub fn running(&self) -> usize {
        self.workers - self.run.available_permits()
    }

    /// A place among the running and waiting requests, or `None` when full.
    pub fn admit(&self) -> Option<Admitted> {
        self.admit.clone().try_acquire_owned().ok().map(Admitted)
    }

    /// Waits for a free worker.
    pub async fn turn(&self) -> Turn {
        let permit = self
            .run
            .clone()
            .acquire_owned()
            .await
            .expect("the pool's semaphore is never closed");
        let slot = self
            .free
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .pop()
            .expect("a run permit always has a free slot");
        Turn {
            free: self.free.clone(),
            slot,
            _permit: permit,
        }
    }
}
