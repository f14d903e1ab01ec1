//! Time per frame of one kernel backend alone (DepthNet on one frame plus
//! PoseNet on three, residual field included), with the same seeded weights
//! and frames as `dpvo bench`, but without the host's dependencies:
//!
//! ```text
//! cargo run --release -p dpvo-core --example frame_time -- edge 9 [--ops] [--backend NAME]
//! ```
//!
//! `--backend` names one of `Backend::available()` ("x86-64 AVX2",
//! "portable", "reference", ...; default the fastest). Prints the backend,
//! the medians of `N` frames after one warm-up (ms), a checksum of the depth
//! map (equal for every backend: the kernels are bit-identical), and with
//! `--ops` each op's median.

use std::time::Instant;

use dpvo_core::flash_writer::{image_len, random_weights, write_image, SplitMix64};
use dpvo_core::kernels::Backend;
use dpvo_core::{DepthNet, FlashImage, Frame, Intrinsics, NetSpec, PoseNet, Preset};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let preset = match args.first().map(String::as_str) {
        Some("tiny") | None => Preset::Tiny,
        Some("edge") => Preset::Edge,
        Some("paper") => Preset::Paper,
        Some(other) => return eprintln!("frame_time: unknown preset {other:?} (tiny, edge or paper)"),
    };
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(5).max(1);
    let backend = match args.iter().position(|a| a == "--backend").map(|i| args.get(i + 1)) {
        None => Backend::fastest(),
        Some(name) => match name.and_then(|n| Backend::by_name(n)) {
            Some(b) => b,
            None => {
                let names: Vec<_> = Backend::available().map(Backend::name).collect();
                return eprintln!("frame_time: --backend {name:?}: not one of {names:?}");
            }
        },
    };
    let spec = NetSpec::preset(preset);
    let (w, h) = (spec.width as usize, spec.height as usize);
    let len = image_len(&spec).expect("preset image length");
    // 8-byte aligned storage: the core reads f16 in place.
    let mut words = vec![0u64; len.div_ceil(8)];
    let bytes: &mut [u8] = &mut bytemuck::cast_slice_mut(&mut words)[..len];
    let k = Intrinsics { fx: w as f32 * 0.58, fy: w as f32 * 0.58, cx: w as f32 / 2.0, cy: h as f32 / 2.0 };
    write_image(&spec, k, random_weights(1), bytes).expect("writing the image");
    let img = FlashImage::new_checked(bytes).expect("image checks");
    let mut rng = SplitMix64(1 ^ 0x00F4_A3E5);
    let mut frame = || (0..w * h * 3).map(|_| (rng.next_u64() >> 56) as u8).collect::<Vec<u8>>();
    let frames = [frame(), frame(), frame()];

    let mut darena = vec![0u8; DepthNet::arena_bytes(&img)];
    let mut depth_net = DepthNet::new(&img, &mut darena).expect("DepthNet");
    depth_net.set_kernels(backend);
    let mut parena = vec![0u8; PoseNet::arena_bytes(&img)];
    let mut pose_net = PoseNet::new(&img, &mut parena).expect("PoseNet");
    pose_net.set_kernels(backend);
    let mut depth = vec![0f32; w * h];
    let mut field = vec![0f32; if pose_net.has_field() { 6 * w * h } else { 0 }];
    let snippet = [Frame::Rgb(&frames[0]), Frame::Rgb(&frames[1]), Frame::Rgb(&frames[2])];
    let (mut dms, mut pms) = (Vec::new(), Vec::new());
    let mut d_ops = vec![Vec::new(); depth_net.program().ops.len()];
    let mut p_ops = vec![Vec::new(); pose_net.program().ops.len()];
    // Per-op times of one frame, reused (nothing allocated while timing).
    let (mut d_op, mut p_op) = (vec![0f64; d_ops.len()], vec![0f64; p_ops.len()]);
    for run in 0..=n {
        d_op.fill(0.0);
        p_op.fill(0.0);
        let t = Instant::now();
        let mut last = t;
        depth_net
            .run_observed(Frame::Rgb(&frames[1]), &mut depth, |i, _, _, _| {
                let now = Instant::now();
                d_op[i] += (now - last).as_secs_f64() * 1e3;
                last = now;
            })
            .expect("DepthNet run");
        let d = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let mut last = t;
        let f = pose_net.has_field().then_some(&mut field[..]);
        pose_net
            .run_observed(snippet, f, |i, _, _, _| {
                let now = Instant::now();
                p_op[i] += (now - last).as_secs_f64() * 1e3;
                last = now;
            })
            .expect("PoseNet run");
        if run > 0 {
            dms.push(d);
            pms.push(t.elapsed().as_secs_f64() * 1e3);
            d_ops.iter_mut().zip(&d_op).for_each(|(v, &x)| v.push(x));
            p_ops.iter_mut().zip(&p_op).for_each(|(v, &x)| v.push(x));
        }
    }
    if args.iter().any(|a| a == "--ops") {
        for (net, ops) in [("depth", &mut d_ops), ("pose", &mut p_ops)] {
            for (i, v) in ops.iter_mut().enumerate() {
                println!("{net} op {i:3}: {:.3} ms", median(v));
            }
        }
    }
    let checksum: f64 = depth.iter().map(|&v| v as f64).sum();
    let (d, p) = (median(&mut dms), median(&mut pms));
    println!(
        "{preset:?}, {}: {:.2} ms/frame (depth {d:.2}, pose {p:.2}), median of {n}; depth checksum {checksum:.6}",
        backend.name(),
        d + p
    );
}
