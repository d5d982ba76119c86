//! The one compute pool: a rayon pool that the detector (its network, letterbox and masks),
//! the pose stage, the workspace build and the SITL renderer all run on, so that on the
//! drone's two cores they take turns instead of three pools of "one thread per core" fighting
//! over them.
//!
//! - **Who creates it**: the first user, lazily ([`shared`]); a binary that wants another size
//!   calls [`init_shared`] before anything computes (`avoharvest --threads N`).
//! - **How it is sized**: `AVOHARVEST_THREADS` when set (1..=[`MAX_THREADS`]), else one thread
//!   per core ([`default_threads`]). The async runtime's workers mostly wait on sockets, so
//!   the compute pool may have every core.
//! - **How tract uses it**: tract-linalg's `multithread-mm` takes an [`Executor`]; the detector
//!   runs each inference inside `multithread_tract_scope(pool.tract_executor(), ..)`, which
//!   installs it for that call only (no process-wide tract default is set), and runs the whole
//!   network on one of the pool's threads, one network at a time
//!   ([`ComputePool::install_alone`]).
//! - **How rayon code uses it**: inside [`ComputePool::run`] or [`ComputePool::install`], with
//!   [`map`] for loops that are the same on any thread count; nothing in this workspace uses
//!   rayon's global pool, which would be a second one.
//!
//! A pool of one thread is allowed: tract then runs on the caller's thread, and so does the
//! work given to [`ComputePool::run`]. Code that claims the same result on any thread count
//! tests it with [`ComputePool::new`] at 1 and 2.

use std::sync::{Arc, Mutex, OnceLock, PoisonError};

use rayon::prelude::*;
use tract_linalg::multithread::Executor;

/// Most threads accepted (a guard against a typo in `AVOHARVEST_THREADS`).
pub const MAX_THREADS: usize = 256;

/// Environment variable that sizes the shared pool.
pub const THREADS_ENV: &str = "AVOHARVEST_THREADS";

/// The pool could not be made as asked.
#[derive(Debug, thiserror::Error)]
pub enum ThreadsError {
    /// Zero, or more than [`MAX_THREADS`].
    #[error("{got} threads requested; use 1..={MAX_THREADS}")]
    Count {
        /// The requested count.
        got: usize,
    },
    /// The OS refused to start the threads.
    #[error("cannot start a {threads}-thread compute pool: {source}")]
    Build {
        /// The requested count.
        threads: usize,
        /// What rayon said.
        #[source]
        source: rayon::ThreadPoolBuildError,
    },
    /// [`init_shared`] came after the shared pool was already made with another size.
    #[error("the compute pool already runs {running} threads ({requested} requested too late)")]
    AlreadyRunning {
        /// Threads of the pool in use.
        running: usize,
        /// Threads asked for.
        requested: usize,
    },
}

/// A handle on a compute pool; clones share the same threads.
#[derive(Clone)]
pub struct ComputePool {
    pool: Arc<rayon::ThreadPool>,
    /// Held while an [`ComputePool::install_alone`] caller's work runs in the pool.
    alone: Arc<Mutex<()>>,
}

impl std::fmt::Debug for ComputePool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ComputePool")
            .field("threads", &self.threads())
            .finish()
    }
}

impl ComputePool {
    /// A pool of `threads` worker threads (named `compute-N`).
    pub fn new(threads: usize) -> Result<Self, ThreadsError> {
        if !(1..=MAX_THREADS).contains(&threads) {
            return Err(ThreadsError::Count { got: threads });
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("compute-{i}"))
            .build()
            .map(|pool| Self {
                pool: Arc::new(pool),
                alone: Arc::new(Mutex::new(())),
            })
            .map_err(|source| ThreadsError::Build { threads, source })
    }

    /// Number of worker threads.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Runs `op` on the pool (rayon parallel iterators inside it use these threads); blocks
    /// the caller until it returns.
    pub fn install<R: Send>(&self, op: impl FnOnce() -> R + Send) -> R {
        self.pool.install(op)
    }

    /// Runs `op` where the pool can share its work out ([`map`]): inside the pool when it has
    /// more than one thread, on the caller's thread when it has one (handing the work to a
    /// single worker gains nothing and moves it off a warm core).
    pub fn run<R: Send>(&self, op: impl FnOnce() -> R + Send) -> R {
        if self.threads() > 1 {
            self.pool.install(op)
        } else {
            op()
        }
    }

    /// Runs `op` as [`ComputePool::run`] does, but never beside another `install_alone`
    /// caller's `op` in the pool: the next one waits on its own thread, outside the pool.
    /// For work that must not be taken up by a pool thread waiting inside another such work
    /// (a tract network: its per-thread scratch stays borrowed across a matrix product, so a
    /// second network started on that thread meanwhile panics). With one thread `op` runs on
    /// the caller's thread, outside the pool, so there is nothing to serialise; called from
    /// one of the pool's own threads, it runs there directly, as a nested `install` would.
    pub fn install_alone<R: Send>(&self, op: impl FnOnce() -> R + Send) -> R {
        if self.threads() <= 1 || self.pool.current_thread_index().is_some() {
            return op();
        }
        // A panic in another caller's op poisons the lock but leaves nothing to repair: the
        // guard protects no data, only the order.
        let _alone = self.alone.lock().unwrap_or_else(PoisonError::into_inner);
        self.pool.install(op)
    }

    /// The executor that points tract-linalg's matrix products at this pool. One thread runs
    /// on the caller instead: no hand-off for nothing to gain.
    pub fn tract_executor(&self) -> Executor {
        if self.threads() <= 1 {
            Executor::SingleThread
        } else {
            Executor::MultiThread(Arc::clone(&self.pool))
        }
    }
}

/// `f` over `items`, the results in their order: shared out over the pool's threads when
/// called on one of them ([`ComputePool::run`], [`ComputePool::install`]), else one by one on
/// the caller's thread (never on rayon's global pool). For loops whose items are independent,
/// so that the answer is the same either way.
pub fn map<T: Send, R: Send>(items: Vec<T>, f: impl Fn(T) -> R + Sync + Send) -> Vec<R> {
    if rayon::current_thread_index().is_some() {
        items.into_par_iter().map(f).collect()
    } else {
        items.into_iter().map(f).collect()
    }
}

static SHARED: OnceLock<ComputePool> = OnceLock::new();

/// Threads of the shared pool when nobody says otherwise: `AVOHARVEST_THREADS` if it holds a
/// count in 1..=[`MAX_THREADS`] (a warning and the default otherwise), else one per core.
pub fn default_threads() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    match std::env::var(THREADS_ENV) {
        Err(_) => cores,
        Ok(s) => match s.trim().parse::<usize>() {
            Ok(n) if (1..=MAX_THREADS).contains(&n) => n,
            _ => {
                tracing::warn!(
                    "{THREADS_ENV}={s:?} is not a thread count in 1..={MAX_THREADS}; using {cores}"
                );
                cores
            }
        },
    }
}

/// Makes the shared pool with `threads` threads. Call it before anything computes; asking
/// again for the size it already has is fine.
pub fn init_shared(threads: usize) -> Result<&'static ComputePool, ThreadsError> {
    let shared = match SHARED.get() {
        Some(p) => p,
        None => {
            let pool = ComputePool::new(threads)?;
            SHARED.get_or_init(|| pool)
        }
    };
    if shared.threads() == threads {
        Ok(shared)
    } else {
        Err(ThreadsError::AlreadyRunning {
            running: shared.threads(),
            requested: threads,
        })
    }
}

/// The process's compute pool, made on first use with [`default_threads`].
///
/// Should the OS refuse to start threads, the pool falls back to one thread, then (if even
/// that fails) the process cannot compute at all and this panics.
pub fn shared() -> &'static ComputePool {
    SHARED.get_or_init(|| {
        let n = default_threads();
        ComputePool::new(n)
            .or_else(|e| {
                tracing::warn!("{e}; computing on one thread");
                ComputePool::new(1)
            })
            .unwrap_or_else(|e| panic!("no compute thread at all: {e}"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pools_run_on_their_own_threads() {
        let two = ComputePool::new(2).unwrap();
        assert_eq!(two.threads(), 2);
        let inside = two.install(rayon::current_num_threads);
        assert_eq!(inside, 2);
        let names: Vec<String> = two.install(|| {
            (0..64)
                .into_par_iter()
                .map(|_| std::thread::current().name().unwrap_or("").to_string())
                .collect()
        });
        assert!(names.iter().all(|n| n.starts_with("compute-")), "{names:?}");
        assert!(matches!(two.tract_executor(), Executor::MultiThread(_)));
        let one = ComputePool::new(1).unwrap();
        assert!(matches!(one.tract_executor(), Executor::SingleThread));
    }

    #[test]
    fn map_keeps_the_order_inside_a_pool_and_outside_one() {
        let squares: Vec<u64> = (0..1000u64).map(|i| i * i).collect();
        let outside = map((0..1000u64).collect(), |i| i * i);
        assert_eq!(outside, squares);
        let two = ComputePool::new(2).unwrap();
        let names = two.run(|| {
            map((0..64).collect(), |_| {
                std::thread::current().name().map(String::from)
            })
        });
        assert!(names
            .iter()
            .all(|n| n.as_deref().is_some_and(|n| n.starts_with("compute-"))));
        assert_eq!(two.run(|| map((0..1000u64).collect(), |i| i * i)), squares);
        // One thread: on the caller's thread, in order.
        let one = ComputePool::new(1).unwrap();
        let here = std::thread::current().id();
        assert!(one
            .run(|| map(vec![(); 8], |_| std::thread::current().id() == here))
            .into_iter()
            .all(|same| same));
    }

    #[test]
    fn install_alone_runs_one_callers_work_at_a_time_on_the_pool() {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let two = ComputePool::new(2).unwrap();
        let (inside, most) = (AtomicUsize::new(0), AtomicUsize::new(0));
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    two.install_alone(|| {
                        assert!(rayon::current_thread_index().is_some(), "off the pool");
                        let now = inside.fetch_add(1, Ordering::SeqCst) + 1;
                        most.fetch_max(now, Ordering::SeqCst);
                        std::thread::sleep(std::time::Duration::from_millis(20));
                        inside.fetch_sub(1, Ordering::SeqCst);
                    })
                });
            }
        });
        assert_eq!(most.load(Ordering::SeqCst), 1);
        // From a pool thread it runs there, without waiting on the lock it may hold.
        assert_eq!(two.install(|| two.install_alone(|| 7)), 7);
        // With one thread, on the caller's thread.
        let here = std::thread::current().id();
        let one = ComputePool::new(1).unwrap();
        assert!(one.install_alone(|| std::thread::current().id() == here));
    }

    #[test]
    fn counts_out_of_range_are_refused() {
        assert!(matches!(
            ComputePool::new(0),
            Err(ThreadsError::Count { got: 0 })
        ));
        assert!(ComputePool::new(MAX_THREADS + 1).is_err());
    }

    #[test]
    fn the_shared_pool_keeps_its_first_size() {
        let n = shared().threads();
        assert!(init_shared(n).is_ok());
        assert!(matches!(
            init_shared(n + 1),
            Err(ThreadsError::AlreadyRunning { running, requested }) if running == n && requested == n + 1
        ));
    }
}
