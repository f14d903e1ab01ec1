//! dpvo on a Cortex-M7 (QEMU's `mps2-an500`): the flash image and a few
//! frames are linked into the board's flash region (`build.rs`); at boot the
//! core validates the image, binds the one static arena, and runs DepthNet,
//! PoseNet and the pose integration on every frame, as `dpvo run` does.
//!
//! Everything it computes goes out through semihosting, one line each:
//! - `boot crc32=XXXXXXXX width=W height=H arena=B frames=F`;
//! - `kernels NAME`: the core's backend the nets run ([`kernels`]);
//! - `depth NNNNNN crc32=XXXXXXXX`: the CRC-32 (ISO-HDLC) of frame NNNNNN's
//!   depth PNG, written here by the core's `write_depth_png` into a static
//!   buffer — the bytes of `dpvo run`'s `depth/NNNNNN.png`;
//! - `pose NNNNNN <KITTI line>`: the line `dpvo run` writes to `poses.txt`;
//! - `done F`.
//!
//! It exits through semihosting with status 0 when every frame ran, and 1
//! after an `error …` line (a refused image, a core error, a panic).

#![no_std]
#![no_main]

use core::fmt;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use crc::{Crc, CRC_32_ISO_HDLC};
use dpvo_core::flash_image::image_crc;
use dpvo_core::kernels::Backend;
use dpvo_core::output_format::{quantise_depth, write_depth_png, KittiLine};
use dpvo_core::pipeline::VoPipeline;
use dpvo_core::pose::odometry::FramePose;
use dpvo_core::FlashImage;

mod linked {
    include!(concat!(env!("OUT_DIR"), "/linked.rs"));
}
use linked::{ARENA_BYTES, DEPTH_LEN, FRAME_BYTES, FRAME_COUNT, PNG_BYTES};

/// Bytes with the alignment of `A` (the image's f16 tensors are read in place).
#[repr(C)]
struct Aligned<A, B: ?Sized> {
    _align: [A; 0],
    bytes: B,
}

/// 64-byte alignment, the arena planner's.
#[repr(C, align(64))]
struct Align64;

static FLASH_IMAGE: &Aligned<Align64, [u8]> = &Aligned { _align: [], bytes: *include_bytes!(concat!(env!("OUT_DIR"), "/flash.dpvo")) };
static FRAMES: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/frames.rgb"));

const PNG_CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

#[entry]
fn main() -> ! {
    // cortex-m-rt hands these to `main` as `&'static mut`, once.
    static mut ARENA: Aligned<Align64, [u8; ARENA_BYTES]> = Aligned { _align: [], bytes: [0; ARENA_BYTES] };
    static mut DEPTH: [f32; DEPTH_LEN] = [0.0; DEPTH_LEN];
    static mut DEPTH_U16: [u16; DEPTH_LEN] = [0; DEPTH_LEN];
    static mut PNG: [u8; PNG_BYTES] = [0; PNG_BYTES];

    match run(&mut ARENA.bytes, DEPTH, DEPTH_U16, PNG) {
        Ok(()) => debug::exit(debug::EXIT_SUCCESS),
        Err(e) => {
            hprintln!("error {}", e);
            debug::exit(debug::EXIT_FAILURE);
        }
    }
    loop {
        cortex_m::asm::bkpt();
    }
}

/// Why the run stopped.
enum Failure {
    /// The core refused the image or the arena, or failed on a frame.
    Core(&'static str, dpvo_core::Error),
    /// The linked frames are not what the image's network takes.
    FrameSize,
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Failure::Core(what, e) => write!(f, "{what}: {e}"),
            Failure::FrameSize => write!(f, "linked frames are not the network's size"),
        }
    }
}

fn run(arena: &'static mut [u8], depth: &mut [f32], depth_u16: &mut [u16], png: &mut [u8]) -> Result<(), Failure> {
    let bytes = &FLASH_IMAGE.bytes;
    let image = FlashImage::new_checked(bytes).map_err(|e| Failure::Core("flash image refused", e))?;
    let spec = *image.spec();
    hprintln!(
        "boot crc32={:08x} width={} height={} arena={} frames={}",
        image_crc(bytes),
        spec.width,
        spec.height,
        ARENA_BYTES,
        FRAME_COUNT
    );
    let mut vo = VoPipeline::new(&image, arena).map_err(|e| Failure::Core("arena refused", e))?;
    vo.set_kernels(kernels());
    hprintln!("kernels {}", kernels().name());
    if vo.frame_bytes() != FRAME_BYTES || vo.depth_len() != DEPTH_LEN {
        return Err(Failure::FrameSize);
    }
    for k in 0..FRAME_COUNT {
        let frame = &FRAMES[k * FRAME_BYTES..(k + 1) * FRAME_BYTES];
        let r = vo.push_frame(Some(frame), depth).map_err(|e| Failure::Core("frame", e))?;
        if r.depth_written {
            quantise_depth(depth, depth_u16).map_err(|e| Failure::Core("depth", e))?;
            let (w, h) = (spec.width as usize, spec.height as usize);
            let n = write_depth_png(depth_u16, w, h, png).map_err(|e| Failure::Core("depth PNG", e))?;
            hprintln!("depth {:06} crc32={:08x}", k, PNG_CRC.checksum(&png[..n]));
        }
        r.poses.for_each(print_pose);
    }
    vo.finish().for_each(print_pose);
    hprintln!("done {}", FRAME_COUNT);
    Ok(())
}

/// The kernels: the fastest this part has.
#[cfg(not(feature = "reference-kernels"))]
fn kernels() -> &'static Backend {
    Backend::fastest()
}

/// The kernels: the scalar reference (feature `reference-kernels`).
#[cfg(feature = "reference-kernels")]
fn kernels() -> &'static Backend {
    Backend::reference()
}

fn print_pose(p: FramePose) {
    hprintln!("pose {:06} {}", p.frame, KittiLine::of(&p));
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    hprintln!("error panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}
