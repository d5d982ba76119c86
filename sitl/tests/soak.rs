//! Soak: back-to-back short missions in one process for `AVOHARVEST_SOAK_S` seconds (an hour
//! by default), each a whole deployment (world, companion, sockets, pseudo-terminal) started
//! and torn down, with the process's resident memory and thread count after each. What one
//! mission leaks (a thread left accepting, a task left running, buffers kept) shows as
//! growth over the run. Ignored: `MALLOC_ARENA_MAX=1 cargo test --release -p avoharvest-sitl
//! --test soak -- --ignored --nocapture`.
//!
//! `MALLOC_ARENA_MAX=1` keeps glibc to one malloc arena. Without it every mission's fresh
//! threads take arenas of their own, and memory those arenas freed stays resident: 15 MiB
//! more per mission over six missions (106 to 180 MiB). With it, resident memory is flat
//! (68.2 to 68.6 MiB over three), so that growth is the allocator's, not a leak. glibc
//! caps arenas at eight per core.

#[path = "support/flight.rs"]
mod flight;

use avoharvest_sitl::demo::Conditions;
use flight::fly;
use std::time::Instant;

/// The process's resident memory (MiB) and thread count, from `/proc/self/status`.
fn footprint() -> (f64, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| -> u64 {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (field("VmRSS:") as f64 / 1024.0, field("Threads:"))
}

#[test]
#[ignore = "an hour of real-time missions; run by hand with MALLOC_ARENA_MAX=1"]
fn back_to_back_missions_keep_memory_and_threads_flat() {
    let secs: f64 = std::env::var("AVOHARVEST_SOAK_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3600.0);
    let t0 = Instant::now();
    let mut rows = Vec::new();
    while t0.elapsed().as_secs_f64() < secs || rows.len() < 3 {
        let f = fly(None, Conditions::default(), &format!("soak{}", rows.len()));
        let s = &f.summary;
        assert_eq!(s.final_ack, "MAV_RESULT_ACCEPTED", "mission {}", rows.len());
        assert_eq!(s.safety_violations, 0, "{:?}", s.violations);
        let _ = std::fs::remove_dir_all(&f.dir);
        let (rss, threads) = footprint();
        eprintln!(
            "soak: mission {} done at {:.0} s: harvested {}/{}, resident {rss:.1} MiB, {threads} threads",
            rows.len() + 1,
            t0.elapsed().as_secs_f64(),
            s.fruits_harvested,
            s.fruits_attempted
        );
        rows.push((rss, threads));
    }
    // After the first two (the detector's and the allocator's warm-up): flat.
    let (rss0, threads0) = rows[1];
    let (rss, threads) = rows[rows.len() - 1];
    eprintln!(
        "soak: {} missions in {:.0} s; resident {rss0:.1} -> {rss:.1} MiB, threads {threads0} -> {threads}",
        rows.len(),
        t0.elapsed().as_secs_f64()
    );
    assert!(threads <= threads0 + 2, "threads {threads0} -> {threads}");
    assert!(
        rss <= rss0 * 1.2 + 16.0,
        "resident {rss0:.1} -> {rss:.1} MiB"
    );
}
