//! Soak: back-to-back short missions in one process for `AVOHARVEST_SOAK_S` seconds (an hour
//! by default), each a whole deployment (world, companion, sockets, pseudo-terminal) started
//! and torn down, with the process's live heap, resident memory and thread count after
//! each. What one mission leaks (a thread left accepting, a task left running, buffers kept)
//! shows as growth over the run. Ignored: `MALLOC_ARENA_MAX=1 cargo test --release -p avoharvest-sitl
//! --test soak -- --ignored --nocapture`.
//!
//! Two measures of memory: the live heap (every allocation counted in and every free out, by
//! this binary's global allocator), which is what a leak grows, and resident memory, which also
//! moves with what the allocator keeps from the OS or gives back: a sample after one mission
//! can be 30 MiB under the next as glibc trims the top of its heap. The run is judged on the
//! peaks of its later half against those of its earlier half (after a warm-up mission), not
//! on one sample.
//!
//! `MALLOC_ARENA_MAX=1` keeps glibc to one malloc arena. Without it every mission's fresh
//! threads take arenas of their own, and memory those arenas freed stays resident: 15 MiB
//! more per mission over six missions (106 to 180 MiB). With it, resident memory stays in a
//! band (64-102 MiB measured) while the live heap is flat (5.3-5.4 MiB after each of 55
//! missions over an hour): that growth was the allocator's, not a leak. glibc caps arenas at
//! eight per core.

#[path = "support/flight.rs"]
mod flight;

use avoharvest_sitl::demo::Conditions;
use flight::fly;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, Ordering};
use std::time::Instant;

/// Bytes the process holds on its heap, over all threads.
static LIVE: AtomicIsize = AtomicIsize::new(0);

/// The system allocator, counting into [`LIVE`].
struct Counting;

// SAFETY: every call is passed on to the system allocator unchanged; the counting is one
// atomic add, which allocates nothing.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            LIVE.fetch_add(layout.size() as isize, Ordering::Relaxed);
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            LIVE.fetch_add(layout.size() as isize, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size() as isize, Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            LIVE.fetch_add(
                new_size as isize - layout.size() as isize,
                Ordering::Relaxed,
            );
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const MIB: f64 = 1024.0 * 1024.0;

/// After one mission: live heap and resident memory (MiB), threads.
#[derive(Clone, Copy)]
struct Footprint {
    live: f64,
    resident: f64,
    threads: u64,
}

/// The process's footprint now: the heap count, and resident memory and thread count from
/// `/proc/self/status`.
fn footprint() -> Footprint {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| -> u64 {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    Footprint {
        live: LIVE.load(Ordering::Relaxed) as f64 / MIB,
        resident: field("VmRSS:") as f64 / 1024.0,
        threads: field("Threads:"),
    }
}

/// The largest of `f` over `rows`.
fn peak(rows: &[Footprint], f: impl Fn(&Footprint) -> f64) -> f64 {
    rows.iter().map(f).fold(f64::MIN, f64::max)
}

#[test]
#[ignore = "an hour of real-time missions; run by hand with MALLOC_ARENA_MAX=1"]
fn back_to_back_missions_keep_memory_and_threads_flat() {
    let secs: f64 = std::env::var("AVOHARVEST_SOAK_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3600.0);
    let t0 = Instant::now();
    let mut rows: Vec<Footprint> = Vec::new();
    while t0.elapsed().as_secs_f64() < secs || rows.len() < 3 {
        let f = fly(None, Conditions::default(), &format!("soak{}", rows.len()));
        let s = &f.summary;
        assert_eq!(s.final_ack, "MAV_RESULT_ACCEPTED", "mission {}", rows.len());
        assert_eq!(s.safety_violations, 0, "{:?}", s.violations);
        let _ = std::fs::remove_dir_all(&f.dir);
        let now = footprint();
        eprintln!(
            "soak: mission {} done at {:.0} s: harvested {}/{}, live heap {:.1} MiB, resident {:.1} MiB, {} threads",
            rows.len() + 1,
            t0.elapsed().as_secs_f64(),
            s.fruits_harvested,
            s.fruits_attempted,
            now.live,
            now.resident,
            now.threads
        );
        rows.push(now);
    }
    // The first mission warms up (the detector's plan, the allocator's arena); the rest, in
    // two halves: the later half's peaks may not stand above the earlier half's.
    let after = &rows[1..];
    let (early, late) = after.split_at(after.len() / 2);
    let (live0, live1) = (peak(early, |r| r.live), peak(late, |r| r.live));
    let (rss0, rss1) = (peak(early, |r| r.resident), peak(late, |r| r.resident));
    let (threads0, threads1) = (
        peak(early, |r| r.threads as f64),
        peak(late, |r| r.threads as f64),
    );
    eprintln!(
        "soak: {} missions in {:.0} s; peaks, missions 2-{} then {}-{}: live heap {live0:.1} -> {live1:.1} MiB, resident {rss0:.1} -> {rss1:.1} MiB, threads {threads0} -> {threads1}",
        rows.len(),
        t0.elapsed().as_secs_f64(),
        early.len() + 1,
        early.len() + 2,
        rows.len()
    );
    assert!(
        threads1 <= threads0 + 2.0,
        "threads {threads0} -> {threads1}"
    );
    assert!(
        live1 <= live0 * 1.05 + 2.0,
        "live heap {live0:.1} -> {live1:.1} MiB"
    );
    assert!(
        rss1 <= rss0 * 1.2 + 16.0,
        "resident {rss0:.1} -> {rss1:.1} MiB"
    );
}
