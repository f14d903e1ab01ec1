//! The device's worker cores: a fixed pool started once at boot that runs the
//! parts of the core's split convolutions ([`dpvo_core::nets::parallel`])
//! without a heap allocation per layer — the way an RTOS would hand work to
//! its other cores.
//!
//! The core's [`Runner`] is a plain `fn`, so the pool is one process-wide
//! static: a job slot (the parts and the work function, with their lifetimes
//! erased), a generation counter the workers wait on, a next-part counter the
//! caller and the workers take parts from, a done counter, and an active
//! counter of workers holding the job. [`run_parts`] withdraws the job and
//! returns only when every part has finished and no worker still holds it,
//! which is what makes handing the borrowed parts to other threads sound.
//! All counters use sequentially consistent ordering.
//!
//! Waiting spins briefly, then yields: a frame of the `tiny` preset has about
//! a hundred convolutions, too many to pay a futex sleep and wake-up for each.

use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicUsize, Ordering};
use std::sync::OnceLock;

use dpvo_core::nets::parallel::{ConvPart, Parallelism, Runner, MAX_PARTS};

use crate::cli_error::CliError;

/// What one split convolution hands to the pool, lifetimes erased.
struct Job {
    parts: *mut ConvPart<'static>,
    len: usize,
    work: *const (dyn Fn(&mut ConvPart<'static>) + Sync),
}

static JOB: AtomicPtr<Job> = AtomicPtr::new(std::ptr::null_mut());
static GENERATION: AtomicUsize = AtomicUsize::new(0);
static NEXT: AtomicUsize = AtomicUsize::new(0);
static DONE: AtomicUsize = AtomicUsize::new(0);
static ACTIVE: AtomicUsize = AtomicUsize::new(0);
static STARTED: OnceLock<usize> = OnceLock::new();
static BUSY: AtomicBool = AtomicBool::new(false);

/// Starts `threads − 1` worker threads (once per process; the caller is the
/// first core) and returns the [`Parallelism`] that uses them.
pub fn start(threads: usize) -> Result<Parallelism, CliError> {
    if !(1..=MAX_PARTS).contains(&threads) {
        return Err(CliError::usage(format!("--threads {threads}: must be 1 to {MAX_PARTS}")));
    }
    if threads == 1 {
        return Ok(Parallelism::SERIAL);
    }
    let started = *STARTED.get_or_init(|| {
        for _ in 1..threads {
            std::thread::spawn(worker);
        }
        threads
    });
    if started != threads {
        return Err(CliError::usage(format!("the core pool already runs {started} threads")));
    }
    let runner: Runner = run_parts;
    Parallelism::new(threads, runner).map_err(|e| CliError::usage(format!("--threads {threads}: {e}")))
}

/// Takes and runs parts of the current job until none is left.
fn drain(job: &Job) {
    loop {
        let i = NEXT.fetch_add(1, Ordering::SeqCst);
        if i >= job.len {
            return;
        }
        // SAFETY: `job` is alive (see `worker` and `run_parts`); index `i`
        // was handed out once by the atomic counter, so no two threads touch
        // the same part; the work function is `Sync` and outlives the job.
        unsafe {
            let part = &mut *job.parts.add(i);
            (*job.work)(part);
        }
        DONE.fetch_add(1, Ordering::SeqCst);
    }
}

fn worker() {
    let mut seen = 0usize;
    loop {
        let g = GENERATION.load(Ordering::SeqCst);
        if g == seen {
            wait_a_little();
            continue;
        }
        seen = g;
        ACTIVE.fetch_add(1, Ordering::SeqCst);
        let job = JOB.load(Ordering::SeqCst);
        if !job.is_null() {
            // SAFETY: a non-null JOB seen after announcing ourselves in ACTIVE
            // stays alive until we leave: `run_parts` withdraws it and then
            // waits for ACTIVE to drop to 0 before its stack frame ends.
            drain(unsafe { &*job });
        }
        ACTIVE.fetch_sub(1, Ordering::SeqCst);
    }
}

fn wait_a_little() {
    for _ in 0..64 {
        std::hint::spin_loop();
    }
    std::thread::yield_now();
}

/// The pool's [`Runner`]: publishes the parts, works on them too, and
/// returns when all are done. Not reentrant: the device runs one net at a time.
fn run_parts(parts: &mut [ConvPart<'_>], work: &(dyn Fn(&mut ConvPart<'_>) + Sync)) {
    if BUSY.swap(true, Ordering::SeqCst) {
        // A second caller at once (not the device's case): run serially.
        for p in parts {
            work(p);
        }
        return;
    }
    // SAFETY: only the lifetimes are erased. The pointers are used by `drain`
    // strictly before this function returns (it waits for DONE == len,
    // withdraws the job and waits for ACTIVE == 0), so the borrowed parts and
    // work outlive every use.
    let job = unsafe {
        Job {
            parts: parts.as_mut_ptr().cast::<ConvPart<'static>>(),
            len: parts.len(),
            work: std::mem::transmute::<
                *const (dyn Fn(&mut ConvPart<'_>) + Sync + '_),
                *const (dyn Fn(&mut ConvPart<'static>) + Sync + 'static),
            >(work as *const _),
        }
    };
    NEXT.store(0, Ordering::SeqCst);
    DONE.store(0, Ordering::SeqCst);
    JOB.store(&job as *const Job as *mut Job, Ordering::SeqCst);
    GENERATION.fetch_add(1, Ordering::SeqCst);
    drain(&job);
    while DONE.load(Ordering::SeqCst) < job.len {
        std::hint::spin_loop();
    }
    JOB.store(std::ptr::null_mut(), Ordering::SeqCst);
    while ACTIVE.load(Ordering::SeqCst) > 0 {
        std::hint::spin_loop();
    }
    BUSY.store(false, Ordering::SeqCst);
}
