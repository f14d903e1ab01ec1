//! Prints, for each preset, parameters, flash-image bytes, arena bytes (plan
//! and lower bound), FLOPs per frame and the reference kernels' time per frame.
//!
//! `cargo run --release -p dpvo-core --example preset_report [-- --skip-paper-timing]`

use std::time::Instant;

use dpvo_core::arena::Plan;
use dpvo_core::flash_writer::{image_len, random_weights, write_image};
use dpvo_core::graph::{Net, Program};
use dpvo_core::kernels::Backend;
use dpvo_core::{DepthNet, FlashImage, Frame, Intrinsics, NetSpec, PoseNet, Preset};

fn main() {
    let skip_paper = std::env::args().any(|a| a == "--skip-paper-timing");
    println!(
        "| preset | input | params depth / pose | flash bytes | arena depth: plan / bound | arena pose: plan / bound | GFLOP/frame depth + pose | ms/frame depth: ref / opt | ms/frame pose (head + field): ref / opt |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for preset in [Preset::Tiny, Preset::Edge, Preset::Paper] {
        let spec = NetSpec::preset(preset);
        let d = Program::build(&spec, Net::Depth).unwrap();
        let p = Program::build(&spec, Net::Pose).unwrap();
        let (pd, pp) = (Plan::new(&d), Plan::new(&p));
        let len = image_len(&spec).unwrap();
        let mut bytes = vec![0u8; len];
        let k = Intrinsics {
            fx: spec.width as f32 * 0.58,
            fy: spec.width as f32 * 0.58,
            cx: spec.width as f32 / 2.0,
            cy: spec.height as f32 / 2.0,
        };
        write_image(&spec, k, random_weights(1), &mut bytes).unwrap();
        let img = FlashImage::new_checked(&bytes).unwrap();
        let (w, h) = (spec.width as usize, spec.height as usize);
        let frame: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
        let reps = if preset == Preset::Tiny { 5 } else { 2 };
        let time = |set: &'static Backend| -> (f64, f64) {
            let mut arena = vec![0u8; DepthNet::arena_bytes(&img)];
            let mut net = DepthNet::new(&img, &mut arena).unwrap();
            net.set_kernels(set);
            let mut depth = vec![0f32; w * h];
            net.run(Frame::Rgb(&frame), &mut depth).unwrap();
            let t = Instant::now();
            for _ in 0..reps {
                net.run(Frame::Rgb(&frame), &mut depth).unwrap();
            }
            let depth_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
            let mut arena = vec![0u8; PoseNet::arena_bytes(&img)];
            let mut pose = PoseNet::new(&img, &mut arena).unwrap();
            pose.set_kernels(set);
            let mut field = vec![0f32; 6 * w * h];
            let f = [Frame::Rgb(&frame), Frame::Rgb(&frame), Frame::Rgb(&frame)];
            pose.run(f, Some(&mut field)).unwrap();
            let t = Instant::now();
            for _ in 0..reps {
                pose.run(f, Some(&mut field)).unwrap();
            }
            (depth_ms, t.elapsed().as_secs_f64() * 1e3 / reps as f64)
        };
        let (ref_d, ref_p) = if preset == Preset::Paper && skip_paper {
            ("skipped".to_string(), "skipped".to_string())
        } else {
            let (d, p) = time(Backend::reference());
            (format!("{d:.1}"), format!("{p:.1}"))
        };
        let (opt_d, opt_p) = time(Backend::fastest());
        println!(
            "| {} | {}×{} | {} / {} | {} | {} / {} | {} / {} | {:.3} + {:.3} | {} / {:.1} | {} / {:.1} |",
            preset.name(),
            w,
            h,
            d.params(),
            p.params(),
            len,
            pd.arena_bytes(),
            pd.lower_bound_bytes(),
            pp.arena_bytes(),
            pp.lower_bound_bytes(),
            d.flops() as f64 / 1e9,
            p.flops() as f64 / 1e9,
            ref_d,
            opt_d,
            ref_p,
            opt_p,
        );
    }
}
