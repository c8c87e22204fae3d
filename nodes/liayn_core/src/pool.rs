//! A second compute thread for the fused kernels, handed work at spin-lock latency.
//!
//! The twin critics give every fused layer two independent halves of ~0.1-1 ms each. A
//! general pool (rayon) parks idle workers on a futex; in a VM, waking one costs tens of
//! microseconds twice per layer, and the benchmark measured no gain from a second core at
//! all. Here one helper thread spins on an atomic while work keeps coming (it parks after
//! [`SPIN`] without any), and the caller spins for the helper's half, so a handoff costs
//! about a cache-line transfer. Both yield between checks once they have spun for
//! [`YIELD_AFTER`], so that on a machine with more busy threads than cores (several trainer
//! processes, a simulator) a spinning thread does not hold a core that the other half needs.
//!
//! [`join`] is the only entry point. When the helper is busy (nested calls, or a second
//! thread of the process training at the same time), the second half runs inline on the
//! caller: never a deadlock, never more threads than were asked for.

use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::OnceLock;
use std::thread::Thread;
use std::time::{Duration, Instant};

/// How long the idle helper spins before it parks.
const SPIN: Duration = Duration::from_millis(1);

/// How long a spinning thread (the idle helper, or a caller waiting for the helper's half)
/// spins before it yields between checks.
const YIELD_AFTER: Duration = Duration::from_micros(50);

/// The helper's slot states.
const EMPTY: u8 = 0;
const FULL: u8 = 1;
const DONE: u8 = 2;

type Job = Box<dyn FnOnce() + Send + 'static>;

struct Helper {
    /// Taken by a caller for the duration of one [`join`].
    busy: AtomicBool,
    state: AtomicU8,
    /// Whether the helper is parked (the caller then unparks it).
    parked: AtomicBool,
    /// Written by the caller holding `busy` while `state == EMPTY`, read by the helper after
    /// it sees `FULL`.
    job: UnsafeCell<Option<Job>>,
    /// The job's panic, handed back to the caller.
    panic: UnsafeCell<Option<Box<dyn std::any::Any + Send>>>,
    thread: OnceLock<Thread>,
}

// SAFETY: `job` and `panic` are only touched by the side that the `state` protocol
// (Release stores, Acquire loads) currently gives them to.
unsafe impl Sync for Helper {}

fn helper() -> &'static Helper {
    static HELPER: OnceLock<&'static Helper> = OnceLock::new();
    HELPER.get_or_init(|| {
        let h: &'static Helper = Box::leak(Box::new(Helper {
            busy: AtomicBool::new(false),
            state: AtomicU8::new(EMPTY),
            parked: AtomicBool::new(false),
            job: UnsafeCell::new(None),
            panic: UnsafeCell::new(None),
            thread: OnceLock::new(),
        }));
        let t = std::thread::Builder::new()
            .name("liayn-kernel-helper".into())
            .spawn(move || h.serve())
            .expect("liayn: cannot start the kernel helper thread");
        let _ = h.thread.set(t.thread().clone());
        h
    })
}

impl Helper {
    fn serve(&self) {
        let mut idle_since = Instant::now();
        let mut spins = 0u32;
        loop {
            if self.state.load(Ordering::Acquire) == FULL {
                // SAFETY: FULL hands `job` to this thread until it stores DONE.
                let job = unsafe { (*self.job.get()).take() };
                if let Some(job) = job {
                    if let Err(p) = catch_unwind(AssertUnwindSafe(job)) {
                        unsafe { *self.panic.get() = Some(p) };
                    }
                }
                self.state.store(DONE, Ordering::Release);
                idle_since = Instant::now();
                spins = 0;
                continue;
            }
            spins += 1;
            if !spins.is_multiple_of(64) {
                std::hint::spin_loop();
                continue;
            }
            let idle = idle_since.elapsed();
            if idle < SPIN {
                // Past the first stretch, offer the core to other runnable threads between
                // checks: a machine with more busy threads than cores keeps its progress.
                if idle > YIELD_AFTER {
                    std::thread::yield_now();
                }
                continue;
            }
            self.parked.store(true, Ordering::SeqCst);
            // Re-check after announcing the park: a job posted in between is not missed,
            // since its poster reads `parked` after storing FULL (both SeqCst).
            if self.state.load(Ordering::SeqCst) != FULL {
                std::thread::park_timeout(Duration::from_millis(100));
            }
            self.parked.store(false, Ordering::SeqCst);
            idle_since = Instant::now();
        }
    }
}

/// Runs `a` on the calling thread and `b` on the helper thread, and returns when both are
/// done. `b` runs inline after `a` when the helper is taken. A panic in either is resumed
/// on the caller once both have finished.
pub fn join<A, B>(a: A, b: B)
where
    A: FnOnce(),
    B: FnOnce() + Send,
{
    let h = helper();
    if h.busy
        .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
        .is_err()
    {
        a();
        b();
        return;
    }
    let job: Box<dyn FnOnce() + Send + '_> = Box::new(b);
    // SAFETY: the job borrows from this stack frame; this function does not return (nor
    // unwind) before the helper has stored DONE, so the borrow outlives its use.
    let job: Job = unsafe { std::mem::transmute(job) };
    unsafe { *h.job.get() = Some(job) };
    h.state.store(FULL, Ordering::SeqCst);
    if h.parked.load(Ordering::SeqCst) {
        if let Some(t) = h.thread.get() {
            t.unpark();
        }
    }
    let ours = catch_unwind(AssertUnwindSafe(a));
    let waiting_since = Instant::now();
    let mut spins = 0u32;
    while h.state.load(Ordering::Acquire) != DONE {
        spins = spins.wrapping_add(1);
        // The helper may have lost its core to another process: after a short spin, yield.
        if spins.is_multiple_of(64) && waiting_since.elapsed() > YIELD_AFTER {
            std::thread::yield_now();
        } else {
            std::hint::spin_loop();
        }
    }
    // SAFETY: DONE hands `panic` back to the caller.
    let theirs = unsafe { (*h.panic.get()).take() };
    h.state.store(EMPTY, Ordering::Relaxed);
    h.busy.store(false, Ordering::Release);
    if let Err(p) = ours {
        resume_unwind(p);
    }
    if let Some(p) = theirs {
        resume_unwind(p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn both_halves_run_and_borrow_the_callers_data() {
        let mut left = vec![0u32; 1000];
        let mut right = vec![0u32; 1000];
        for round in 0..2000u32 {
            join(
                || left.iter_mut().for_each(|x| *x += round),
                || right.iter_mut().for_each(|x| *x += 2 * round),
            );
        }
        let s: u32 = (0..2000).sum();
        assert!(left.iter().all(|&x| x == s));
        assert!(right.iter().all(|&x| x == 2 * s));
    }

    #[test]
    fn the_helper_runs_on_another_thread_and_a_nested_join_runs_inline() {
        let caller = std::thread::current().id();
        // Other tests share the helper: retry until this join got it.
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(20) {
            let (mut outer, mut inner) = (None, None);
            join(
                || {
                    // Nested inside the caller's half: the helper is taken, so both run here.
                    join(|| {}, || inner = Some(std::thread::current().id()));
                },
                || outer = Some(std::thread::current().id()),
            );
            if outer.unwrap() != caller {
                assert_eq!(inner.unwrap(), caller);
                return;
            }
        }
        panic!("the helper thread never took a job");
    }

    #[test]
    fn concurrent_callers_from_many_threads_all_finish() {
        let count = AtomicUsize::new(0);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    for _ in 0..500 {
                        join(
                            || {
                                count.fetch_add(1, Ordering::Relaxed);
                            },
                            || {
                                count.fetch_add(1, Ordering::Relaxed);
                            },
                        );
                    }
                });
            }
        });
        assert_eq!(count.load(Ordering::Relaxed), 4 * 500 * 2);
    }

    #[test]
    fn a_panic_on_the_helper_reaches_the_caller_and_the_helper_survives() {
        let r = catch_unwind(|| join(|| {}, || panic!("helper half")));
        assert!(r.is_err());
        let mut ran = false;
        join(|| {}, || ran = true);
        assert!(ran);
    }

    #[test]
    fn a_parked_helper_is_woken() {
        let mut ran = false;
        join(|| {}, || ()); // start it
        std::thread::sleep(SPIN * 3);
        join(|| {}, || ran = true);
        assert!(ran);
    }
}
