//! dpvo-firmware-sim: the edge device around the core, simulated on a host the
//! way TensorFlow Lite Micro users test before flashing a board. The binary
//! `dpvo-fw` is [`run`] behind a counting global allocator
//! ([`alloc_guard::CountingAlloc`]), which is what makes `allocations_in_loop`
//! a measurement: without it installed (a library caller), the count reads 0.
//!
//! Boot order: read the flash image once (and flip `--flip-bit`), validate it
//! with the core (a refusal exits 2 with the core's message), bind the one
//! arena (`--arena-bytes` too small exits 2 with the core's arena error),
//! decode and resize the frames (the feed, timed apart), run the per-frame
//! loop with the allocation counter armed, write `OUT/poses.txt`,
//! `OUT/depth/%06d.png` and `OUT/report.json`, and print the report.

pub mod alloc_guard;
pub mod atomic_write;
pub mod cli_error;
pub mod core_pool;
pub mod device;
pub mod feed;
pub mod report;

use std::path::PathBuf;

use crate::cli_error::CliError;

/// The slowest camera `--fps` paces (ten seconds a frame).
pub const MIN_FPS: f64 = 0.1;
/// The fastest camera `--fps` paces.
pub const MAX_FPS: f64 = 10_000.0;
/// The largest `--arena-bytes` (1 GiB): more than any preset needs, less than
/// the host can be asked to commit without thrashing.
pub const MAX_ARENA_BYTES: usize = 1 << 30;

/// `dpvo-fw run`.
#[derive(Debug, Clone, clap::Args)]
pub struct DeviceRunArgs {
    /// The flash image (`dpvo export` or the core's writer).
    #[arg(long)]
    pub flash: PathBuf,
    /// Dataset root: frames under DIR/sequences/NN/image_2 (or image_0).
    #[arg(long)]
    pub data: PathBuf,
    /// Sequence name, e.g. 00.
    #[arg(long)]
    pub sequence: String,
    /// Output directory (poses.txt, depth/, report.json).
    #[arg(long)]
    pub out: PathBuf,
    /// RAM arena size in bytes (default: what the image header says the pipeline needs).
    #[arg(long)]
    pub arena_bytes: Option<usize>,
    /// Flip bit K of the flash image after loading (byte K/8, bit K%8): fault injection.
    #[arg(long)]
    pub flip_bit: Option<u64>,
    /// Drop this fraction of frames (seeded, 0..=1); dropped frames hold the last pose.
    #[arg(long, default_value_t = 0.0)]
    pub drop_frames: f64,
    /// Camera rate: pace frames at F per second and count deadline misses.
    #[arg(long)]
    pub fps: Option<f64>,
    /// Seed of the drop pattern (only with --drop-frames).
    #[arg(long, default_value_t = 0, requires = "drop_frames")]
    pub seed: u64,
    /// Run only the first K frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Cores: split each convolution over this many threads of a pool
    /// started at boot (bit-identical outputs; no allocation per layer).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Which kernels the nets run: the fastest this build has, or the scalar
    /// reference (the same output bytes, slower; for checking a build).
    #[arg(long, value_enum, default_value_t = KernelChoice::Optimized)]
    pub kernels: KernelChoice,
    /// Print the JSON report on stdout.
    #[arg(long)]
    pub json: bool,
}

/// `--kernels`: which [`dpvo_core::kernels::Backend`] the nets run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum KernelChoice {
    /// The fastest kernels this CPU runs ([`dpvo_core::kernels::Backend::fastest`]:
    /// NEON on aarch64, AVX-512 or AVX2 on x86-64).
    Optimized,
    /// The scalar reference everywhere.
    Reference,
}

impl KernelChoice {
    /// The backend of this choice.
    pub fn backend(self) -> &'static dpvo_core::kernels::Backend {
        match self {
            KernelChoice::Optimized => dpvo_core::kernels::Backend::fastest(),
            KernelChoice::Reference => dpvo_core::kernels::Backend::reference(),
        }
    }
}

/// Boots from `a.flash` and runs the sequence; see the crate docs.
pub fn run(a: &DeviceRunArgs) -> Result<(), CliError> {
    if !(0.0..=1.0).contains(&a.drop_frames) {
        return Err(CliError::usage(format!("--drop-frames {} must be in 0..=1", a.drop_frames)));
    }
    if let Some(f) = a.fps {
        if !(MIN_FPS..=MAX_FPS).contains(&f) {
            return Err(CliError::usage(format!("--fps {f}: must be a camera rate from {MIN_FPS} to {MAX_FPS} frames per second")));
        }
    }
    if let Some(n) = a.arena_bytes {
        if n > MAX_ARENA_BYTES {
            return Err(CliError::usage(format!("--arena-bytes {n}: more than the {MAX_ARENA_BYTES} bytes a device arena may have")));
        }
    }
    if a.frames == Some(0) {
        return Err(CliError::usage("--frames must be at least 1"));
    }

    // Flash: read once, read-only from here on, validated at boot.
    let flash = device::load_flash(&a.flash, a.flip_bit)?;
    let flash: &[u8] = &flash;
    let image = device::boot(&a.flash, flash)?;
    let spec = *image.spec();
    let (w, h) = (spec.width as u32, spec.height as u32);
    eprintln!(
        "dpvo-fw: booted {} ({} bytes, preset {}, {w}×{h}, {} tensors)",
        a.flash.display(),
        flash.len(),
        spec.preset.name(),
        image.tensor_count()
    );
    let layout = dpvo_core::pipeline::ArenaLayout::of(&image);
    if let Some(n) = a.arena_bytes {
        // Check now, before the feed's work; the pipeline checks again when it binds.
        let probe_needed = layout.total();
        if n < probe_needed {
            return Err(CliError::usage(format!(
                "--arena-bytes {n} refused: {}",
                dpvo_core::Error::ArenaTooSmall { needed: probe_needed, got: n }
            )));
        }
    }

    // Sensor: decode and resize every frame before the loop.
    let seq = feed::discover(&a.data, &a.sequence, a.frames)?;
    eprintln!("dpvo-fw: decoding {} frames from {}", seq.files.len(), seq.image_dir.display());
    let frames = feed::load(&seq, w, h)?;
    eprintln!("dpvo-fw: feed ready in {:.1} ms; running", frames.decode_ms);

    let settings = device::Settings {
        arena_bytes: a.arena_bytes,
        drop_frames: a.drop_frames,
        fps: a.fps,
        seed: a.seed,
        parallelism: core_pool::start(a.threads)?,
        kernels: a.kernels.backend(),
    };
    std::fs::create_dir_all(a.out.join("depth")).map_err(|e| CliError::input(&a.out, format!("cannot create output directory: {e}")))?;
    let out = device::run(&image, &frames, &settings)?;
    report::write_outputs(&a.out, &out, w, h)?;

    let cx = report::Context {
        flash_bytes: flash.len(),
        fps: a.fps,
        feed_ms: frames.decode_ms,
        preset: spec.preset.name(),
        size: (w, h),
        image_dir: &seq.image_dir,
        source_size: frames.source_size,
        threads: a.threads,
        pose_mirror_average: image.pose_mirror_average(),
        pose_photometric_refine: image.pose_photometric_refine(),
        unreadable: &frames.unreadable,
    };
    let rep = report::Report::new(&out, &cx);
    let json = serde_json::to_string_pretty(&rep).map_err(|e| CliError::internal(format!("JSON: {e}")))?;
    atomic_write::write_atomic(&a.out.join("report.json"), format!("{json}\n").as_bytes())?;
    eprintln!(
        "dpvo-fw: {} frames ({} dropped, {} estimated), latency p50 {:.2} ms p99 {:.2} ms, {} allocations in the loop, arena {}/{} bytes; wrote {}",
        rep.frames,
        rep.frames_dropped,
        rep.frames_estimated,
        rep.latency_ms_p50,
        rep.latency_ms_p99,
        rep.allocations_in_loop,
        rep.arena_bytes_used,
        rep.arena_bytes,
        a.out.display()
    );
    if a.json {
        println!("{json}");
    }
    if rep.allocations_in_loop != 0 {
        return Err(CliError::internal(format!("{} heap allocations in the per-frame loop", rep.allocations_in_loop)));
    }
    Ok(())
}
