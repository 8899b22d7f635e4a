//! A fixed team of worker threads for the step's parallel loops: one range per thread, the
//! caller working range 0, the others spinning between loops instead of sleeping.
//!
//! Why not rayon here: a step runs eight short parallel loops (a few hundred µs each on a soil
//! bin). rayon's idle workers sleep after a few µs, and waking a sleeping vCPU costs 100 µs or
//! more on a virtual machine, so the soil bin gained only 5 % from a second core. The team's
//! workers spin for `SPIN` (2 ms) after each loop (long enough to span the step's serial parts),
//! yielding their core between checks after `YIELD_AFTER`, then park, so a team that is not used
//! costs nothing. [`Team::run`] and [`Team::map`] cut work into the same contiguous ranges for a
//! given thread count; [`Team::grains`] lets a thread that is done
//! take grains of another's range, so which thread runs an item depends on timing, and its callers
//! compute each item independently of where it runs. Either way results do not depend on timing.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long an idle worker spins for the next loop before it parks.
const SPIN: Duration = Duration::from_millis(2);

/// How long a waiting thread spins before it starts yielding its core between checks. On a free
/// core a yield returns at once, so waiting stays as quick; on a shared one (two simulations, a
/// parallel test run) the other process gets the core while we wait instead of while we work.
/// With yields only after `SPIN`, the lane-law test (two-thread runs of a small cluster) took
/// 45.8 s beside two busy threads of another process, 0.27 s beside the same threads at nice 19,
/// and 0.39 s with yields after this. Balanced parallel loops end within it, so a free machine
/// rarely yields.
const YIELD_AFTER: Duration = Duration::from_micros(200);

/// The job of one loop: called with each range index.
type Job<'a> = &'a (dyn Fn(usize) + Sync);

/// A panic payload carried from a worker to the caller.
type Payload = Box<dyn std::any::Any + Send>;

/// State shared between the caller and the workers.
struct Shared {
    /// Bumped once per loop; a worker runs the job when it sees a new value.
    epoch: AtomicU64,
    /// Workers finished with the current loop.
    done: AtomicUsize,
    /// The current job, as a pointer to a [`Job`] on the caller's stack.
    job: AtomicPtr<()>,
    /// Workers parked on `wake`.
    sleepers: AtomicUsize,
    quit: AtomicBool,
    lock: Mutex<()>,
    wake: Condvar,
    /// The first panic of a worker in the current loop.
    panic: Mutex<Option<Payload>>,
}

/// A team of `threads` threads (the caller and `threads − 1` workers).
pub struct Team {
    threads: usize,
    shared: Arc<Shared>,
    /// Set while a loop runs: a second caller at the same time runs its loop alone.
    busy: AtomicBool,
    handles: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Team {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Team").field("threads", &self.threads).finish()
    }
}

impl Team {
    /// A team of `threads` (at least 1); fewer when the system refuses more threads (only speed
    /// depends on it: a loop's ranges follow [`Team::threads`]).
    pub fn new(threads: usize) -> Team {
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            done: AtomicUsize::new(0),
            job: AtomicPtr::new(std::ptr::null_mut()),
            sleepers: AtomicUsize::new(0),
            quit: AtomicBool::new(false),
            lock: Mutex::new(()),
            wake: Condvar::new(),
            panic: Mutex::new(None),
        });
        let mut handles = Vec::new();
        for r in 1..threads.max(1) {
            let s = shared.clone();
            match std::thread::Builder::new()
                .name(format!("shovel-sim-{r}"))
                .spawn(move || worker(&s, r))
            {
                Ok(h) => handles.push(h),
                Err(_) => break,
            }
        }
        Team {
            threads: handles.len() + 1,
            shared,
            busy: AtomicBool::new(false),
            handles,
        }
    }

    /// Number of threads, the caller included.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Length of each of the `threads()` contiguous ranges `n` items are cut into (≥ 1).
    pub fn chunk(&self, n: usize) -> usize {
        n.div_ceil(self.threads).max(1)
    }

    /// Calls `f(r)` for every range `r` in `0..threads()`, range 0 on this thread, and returns
    /// when all are done; a panic in any range is raised here.
    pub fn run(&self, f: &(dyn Fn(usize) + Sync)) {
        if self.threads == 1 || self.busy.swap(true, Ordering::Acquire) {
            (0..self.threads).for_each(f);
            return;
        }
        let s = &*self.shared;
        let job: Job<'_> = f;
        s.done.store(0, Ordering::Relaxed);
        s.job.store(&job as *const Job<'_> as *mut (), Ordering::Relaxed);
        // SeqCst pairs with the parking worker's: it sees the new epoch or we see it asleep.
        s.epoch.fetch_add(1, Ordering::SeqCst);
        if s.sleepers.load(Ordering::SeqCst) > 0 {
            let _g = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            s.wake.notify_all();
        }
        let mine = catch_unwind(AssertUnwindSafe(|| f(0)));
        let start = Instant::now();
        let mut spins = 0u32;
        while s.done.load(Ordering::Acquire) < self.threads - 1 {
            spins = spins.wrapping_add(1);
            // A worker that lost its core gets it back sooner if we yield ours.
            if spins.is_multiple_of(256) && start.elapsed() > YIELD_AFTER {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
        // The workers' panic is taken before the team is released: a loop started by another
        // caller right after must not see (or lose) this one's.
        let theirs = s.panic.lock().unwrap_or_else(|e| e.into_inner()).take();
        self.busy.store(false, Ordering::Release);
        if let Err(p) = mine {
            resume_unwind(p);
        }
        if let Some(p) = theirs {
            resume_unwind(p);
        }
    }

    /// A grain for [`Team::grains`] over `n` per-item steps: about 16 per thread, so a thread that
    /// finishes early can take a small share of a slower one's work, yet large enough that
    /// claiming them (an atomic each) costs little against the work (≥ 256 items, a microsecond
    /// or more).
    pub fn grain_for(&self, n: usize) -> usize {
        (n / (16 * self.threads)).max(256)
    }

    /// [`Team::grains`] with the grain of [`Team::grain_for`].
    #[inline]
    pub fn each_grain(&self, n: usize, f: &(dyn Fn(usize, usize, usize) + Sync)) {
        self.grains(n, self.grain_for(n), f)
    }

    /// Calls `f(r, lo, hi)` on every grain `lo..hi` of `0..n` once, `r` the thread running it.
    /// The grains are the blocks of `grain` items (the last may be shorter). Thread r starts on
    /// its own contiguous range of them, front to back; when done it takes grains from the back
    /// of the others' ranges, so a thread that runs slower for a moment (a shared host's vCPU) is
    /// helped instead of waited for. Which thread runs a grain varies: `f` must give each item
    /// the same result wherever it runs.
    pub fn grains(&self, n: usize, grain: usize, f: &(dyn Fn(usize, usize, usize) + Sync)) {
        self.grains_after(n, grain, &|_| {}, f)
    }

    /// [`Team::each_grain`] with `first(r)` run by each thread r before it takes any grain: a
    /// small job of its own (one thread's share of some serial work) that then costs no loop
    /// of its own, the grains' sharing evening out its time.
    pub fn each_grain_after(&self, n: usize, first: &(dyn Fn(usize) + Sync), f: &(dyn Fn(usize, usize, usize) + Sync)) {
        self.grains_after(n, self.grain_for(n), first, f)
    }

    fn grains_after(
        &self,
        n: usize,
        grain: usize,
        first: &(dyn Fn(usize) + Sync),
        f: &(dyn Fn(usize, usize, usize) + Sync),
    ) {
        let grain = grain.max(1);
        let per = n.div_ceil(self.threads).div_ceil(grain) * grain;
        if n > u32::MAX as usize {
            // Beyond the packed bounds: each thread its own range's grains, none taken.
            return self.run(&|r| {
                first(r);
                let (mut lo, hi) = ((r * per).min(n), ((r + 1) * per).min(n));
                while lo < hi {
                    let end = (lo + grain).min(hi);
                    f(r, lo, end);
                    lo = end;
                }
            });
        }
        let left: Vec<Left> = (0..self.threads)
            .map(|r| Left::new((r * per).min(n), ((r + 1) * per).min(n)))
            .collect();
        self.run(&|r| {
            first(r);
            while let Some((lo, hi)) = left[r].take(grain, true) {
                f(r, lo, hi);
            }
            for k in (1..self.threads).map(|d| (r + d) % self.threads) {
                while let Some((lo, hi)) = left[k].take(grain, false) {
                    f(r, lo, hi);
                }
            }
        });
    }

    /// Applies `f(k, item)` to every item, the items cut into `threads()` contiguous runs (one
    /// per thread), and returns the results in item order.
    pub fn map<T: Send, R: Send>(&self, items: Vec<T>, f: impl Fn(usize, T) -> R + Sync) -> Vec<R> {
        let n = items.len();
        let per = self.chunk(n);
        let mut input: Vec<Option<T>> = items.into_iter().map(Some).collect();
        let mut output: Vec<Option<R>> = (0..n).map(|_| None).collect();
        let (inp, out) = (Slots(input.as_mut_ptr()), Slots(output.as_mut_ptr()));
        self.run(&|r| {
            for k in (r * per).min(n)..((r + 1) * per).min(n) {
                // SAFETY: each index k belongs to exactly one range r, so no two threads touch the
                // same slot, and both vectors outlive `run`, which waits for every range.
                unsafe {
                    if let Some(t) = (*inp.at(k)).take() {
                        *out.at(k) = Some(f(k, t));
                    }
                }
            }
        });
        // Every slot is filled once `run` returns (a range that panicked re-raised it above).
        output
            .into_iter()
            .map(|o| o.expect("a range left its slot empty"))
            .collect()
    }
}

/// Grains of one [`Team::grains`] loop still to run in one thread's range: the front (next
/// grain from the start) in the low half, the back (end of what is left) in the high half. On its
/// own cache line, so the owner's claims do not slow the other threads.
#[repr(align(64))]
struct Left(AtomicU64);

impl Left {
    fn new(lo: usize, hi: usize) -> Left {
        Left(AtomicU64::new(lo as u64 | (hi as u64) << 32))
    }

    /// Takes the next grain from the front (the owner), or from the back (a helper), as `(lo,
    /// hi)`; every grain boundary is a multiple of `grain` (or the end of the items).
    fn take(&self, grain: usize, front: bool) -> Option<(usize, usize)> {
        let mut cur = self.0.load(Ordering::Acquire);
        loop {
            let (lo, hi) = ((cur & 0xffff_ffff) as usize, (cur >> 32) as usize);
            if lo >= hi {
                return None;
            }
            let (got, next) = if front {
                let end = ((lo / grain + 1) * grain).min(hi);
                ((lo, end), end as u64 | (hi as u64) << 32)
            } else {
                let start = ((hi - 1) / grain * grain).max(lo);
                ((start, hi), lo as u64 | (start as u64) << 32)
            };
            match self
                .0
                .compare_exchange_weak(cur, next, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => return Some(got),
                Err(now) => cur = now,
            }
        }
    }
}

/// A mutable slice whose disjoint pieces the grains of one [`Team::grains`] loop borrow.
pub struct Parts<'a, T> {
    ptr: *mut T,
    len: usize,
    _slice: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: the pieces handed out are disjoint (the caller's promise in `Parts::get`), so sharing
// the wrapper between threads is sharing `&mut` pieces of a `Send` slice.
unsafe impl<T: Send> Sync for Parts<'_, T> {}

impl<'a, T> Parts<'a, T> {
    /// Wraps `slice` for one loop.
    pub fn new(slice: &'a mut [T]) -> Self {
        Parts {
            ptr: slice.as_mut_ptr(),
            len: slice.len(),
            _slice: std::marker::PhantomData,
        }
    }

    /// Items `lo..hi` (clamped to the slice's end, so a shorter slice gives a shorter piece).
    ///
    /// # Safety
    /// No two pieces alive at the same time may overlap: in a loop over the slice's items, ask
    /// only for the bounds of the grain being run; for per-thread state, only for the running
    /// thread's own index.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn get(&self, lo: usize, hi: usize) -> &'a mut [T] {
        let hi = hi.min(self.len);
        let lo = lo.min(hi);
        // SAFETY: in bounds; disjointness is the caller's promise above.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(lo), hi - lo) }
    }
}

/// A raw pointer to slots that the ranges of one loop share out.
struct Slots<T>(*mut T);

impl<T> Slots<T> {
    /// Pointer to slot `k` (a method, so closures capture the whole wrapper).
    fn at(&self, k: usize) -> *mut T {
        // SAFETY (of the callers): k is within the vector the pointer came from.
        unsafe { self.0.add(k) }
    }
}

// SAFETY: the slots are only reached through disjoint indices while their vector is alive.
unsafe impl<T: Send> Sync for Slots<T> {}

impl Drop for Team {
    fn drop(&mut self) {
        let s = &*self.shared;
        s.quit.store(true, Ordering::SeqCst);
        {
            let _g = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            s.wake.notify_all();
        }
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

/// A worker's life: wait for a new epoch (spinning, then parked), run its range, report done.
fn worker(s: &Shared, r: usize) {
    let mut seen = 0;
    loop {
        let start = Instant::now();
        let mut spins = 0u32;
        loop {
            let e = s.epoch.load(Ordering::Acquire);
            if e != seen {
                seen = e;
                break;
            }
            if s.quit.load(Ordering::Relaxed) {
                return;
            }
            spins = spins.wrapping_add(1);
            if !spins.is_multiple_of(256) {
                std::hint::spin_loop();
                continue;
            }
            let waited = start.elapsed();
            if waited < SPIN {
                if waited > YIELD_AFTER {
                    std::thread::yield_now();
                }
                continue;
            }
            let g = s.lock.lock().unwrap_or_else(|e| e.into_inner());
            s.sleepers.fetch_add(1, Ordering::SeqCst);
            let g = s
                .wake
                .wait_while(g, |_| {
                    s.epoch.load(Ordering::SeqCst) == seen && !s.quit.load(Ordering::SeqCst)
                })
                .unwrap_or_else(|e| e.into_inner());
            s.sleepers.fetch_sub(1, Ordering::SeqCst);
            drop(g);
        }
        // SAFETY: the caller stored a pointer to its job before bumping the epoch, and waits in
        // `run` until this worker reports done, so the job outlives this call.
        let job: Job<'_> = unsafe { *(s.job.load(Ordering::Acquire) as *const Job<'_>) };
        if let Err(p) = catch_unwind(AssertUnwindSafe(|| job(r))) {
            s.panic.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert(p);
        }
        s.done.fetch_add(1, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_range_runs_once_per_loop() {
        for threads in 1..=3 {
            let team = Team::new(threads);
            let hits: Vec<AtomicUsize> = (0..team.threads()).map(|_| AtomicUsize::new(0)).collect();
            for _ in 0..1000 {
                team.run(&|r| {
                    hits[r].fetch_add(1, Ordering::Relaxed);
                });
            }
            assert!(
                hits.iter().all(|h| h.load(Ordering::Relaxed) == 1000),
                "{threads} threads"
            );
        }
    }

    #[test]
    fn map_keeps_item_order_and_moves_items() {
        let team = Team::new(2);
        for n in [0, 1, 2, 5, 100] {
            let items: Vec<Vec<u32>> = (0..n).map(|k| vec![k; 3]).collect();
            let out = team.map(items, |k, v| (k as u32, v.iter().sum::<u32>()));
            assert_eq!(out, (0..n).map(|k| (k, 3 * k)).collect::<Vec<_>>());
        }
    }

    #[test]
    fn grains_cover_every_item_once_on_aligned_bounds_and_a_slow_thread_is_helped() {
        for threads in 1..=3 {
            let team = Team::new(threads);
            for (n, grain) in [(0, 4), (1, 4), (10, 3), (1000, 16), (1001, 1000), (37, 1)] {
                let hits: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
                team.grains(n, grain, &|_, lo, hi| {
                    assert!(lo < hi && hi <= n && lo % grain == 0 && (hi % grain == 0 || hi == n));
                    assert!(hi - lo <= grain);
                    for h in &hits[lo..hi] {
                        h.fetch_add(1, Ordering::Relaxed);
                    }
                });
                assert!(
                    hits.iter().all(|h| h.load(Ordering::Relaxed) == 1),
                    "{threads} threads, {n} items"
                );
            }
        }
        // The thread running the first grain stalls until the other has run every other grain,
        // its own range's and the rest of the stalled one's (or 20 s pass, on a machine too
        // loaded).
        let team = Team::new(2);
        let by = [AtomicUsize::new(0), AtomicUsize::new(0)];
        let first = AtomicBool::new(true);
        team.grains(64, 1, &|r, _, _| {
            let start = Instant::now();
            if first.swap(false, Ordering::Relaxed) {
                while by[1 - r].load(Ordering::Relaxed) < 63 && start.elapsed() < Duration::from_secs(20) {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            by[r].fetch_add(1, Ordering::Relaxed);
        });
        let mut by = by.each_ref().map(|b| b.load(Ordering::Relaxed));
        by.sort();
        assert_eq!(by, [1, 63], "grains run by the stalled thread and by the other");
    }

    #[test]
    fn grains_called_inside_a_loop_of_the_same_team_run_on_the_caller_and_cover_every_item() {
        let team = Team::new(2);
        let hits: Vec<AtomicUsize> = (0..100).map(|_| AtomicUsize::new(0)).collect();
        team.run(&|_| {
            // The team is busy: each range's caller runs every grain itself.
            team.grains(100, 8, &|_, lo, hi| {
                for h in &hits[lo..hi] {
                    h.fetch_add(1, Ordering::Relaxed);
                }
            });
        });
        assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 2));
    }

    #[test]
    fn parts_hand_out_the_pieces_of_their_slice() {
        let mut v: Vec<u32> = vec![0; 100];
        let team = Team::new(2);
        {
            let parts = Parts::new(&mut v);
            team.grains(100, 7, &|_, lo, hi| {
                // SAFETY: one call per grain, grains disjoint.
                for (k, x) in unsafe { parts.get(lo, hi) }.iter_mut().enumerate() {
                    *x = (lo + k) as u32;
                }
            });
            // SAFETY: no other piece is alive.
            assert_eq!(unsafe { parts.get(95, 200) }.len(), 5);
        }
        assert_eq!(v, (0..100).collect::<Vec<u32>>());
    }

    #[test]
    fn a_parked_team_wakes_for_the_next_loop() {
        let team = Team::new(2);
        let hits = AtomicUsize::new(0);
        for _ in 0..3 {
            std::thread::sleep(SPIN * 3);
            team.run(&|_| {
                hits.fetch_add(1, Ordering::Relaxed);
            });
        }
        assert_eq!(hits.load(Ordering::Relaxed), 6);
    }

    #[test]
    fn a_worker_panic_reaches_the_caller_and_the_team_goes_on() {
        let team = Team::new(2);
        let caught = catch_unwind(AssertUnwindSafe(|| team.run(&|r| assert!(r != 1, "range one fails"))));
        assert!(caught.is_err());
        let hits = AtomicUsize::new(0);
        team.run(&|_| {
            hits.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(hits.load(Ordering::Relaxed), 2);
    }
}
