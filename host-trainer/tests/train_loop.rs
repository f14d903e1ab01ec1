//! The training loop on tiny synthetic sequences: gradients reach both
//! networks, a few steps lower the loss, a resumed run reproduces the
//! uninterrupted run's losses bit for bit, and a checkpoint holds the
//! networks that validation scored.

mod train_common;

use std::path::Path;

use burn::module::{Module, RunningState};
use burn::tensor::{Device, Tensor};
use dpvo_trainer::datasets::SceneKind;
use dpvo_trainer::learn::train::{
    adam, compute_losses, load_run, read_run_config, restore_checkpoint, Nets, StopRule, TrainConfig, Trainer,
};

fn dataset(root: &Path) {
    train_common::synth(root, "00", SceneKind::Tunnel, 10, 3);
    train_common::synth(root, "01", SceneKind::Urban, 10, 4);
}

fn config(root: &Path) -> TrainConfig {
    let mut c = TrainConfig::new(&train_common::small_spec(), root.to_path_buf(), vec!["00".into(), "01".into()]);
    c.batch = 2;
    c.lr = 2e-3;
    c.checkpoint_every = 3;
    c.val_every = 0;
    // Rotation augmentation on, so that resume covers its random draws.
    c.rotation_deg = 3.0;
    c
}

fn device() -> Device {
    Device::flex().autodiff()
}

/// A new run `run` on the test sequences in a temporary directory (kept
/// alive by the returned guard).
fn fresh_trainer() -> (tempfile::TempDir, Trainer) {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let t = Trainer::open(config(dir.path()), &dir.path().join("run"), false, device()).unwrap();
    (dir, t)
}

#[test]
fn gradients_reach_both_networks() {
    let (_dir, mut t) = fresh_trainer();
    let batch = t.batch(0);
    let terms = compute_losses(&t.nets, &batch, &t.config.loss);
    let grads = terms.total.backward();
    let g = |p: &Tensor<4>| -> f32 { p.grad(&grads).expect("gradient").abs().sum().into_scalar() };
    let depth_stem = g(&t.nets.depth.stem.conv.weight.val());
    let depth_disp = g(&t.nets.depth.disp.weight.val());
    let pose_enc = g(&t.nets.pose.enc[0].conv.weight.val());
    let pose_head = g(&t.nets.pose.head.weight.val());
    let field = g(&t.nets.pose.field.as_ref().unwrap().weight.val());
    for (name, v) in
        [("depth stem", depth_stem), ("depth disp", depth_disp), ("pose conv1", pose_enc), ("pose head", pose_head), ("pose field", field)]
    {
        assert!(v.is_finite() && v > 0.0, "{name}: gradient {v}");
    }
    let s = t.nets.pose.trans_log_scale.val().grad(&grads).expect("scale gradient").abs().sum().into_scalar::<f32>();
    assert!(s > 0.0);
    assert!(t.nets.num_params() > 0);
}

/// Runs initialised at once on several threads each get their seed's
/// weights, as a run initialised alone does: Burn's random generator is one
/// per process, and the test harness (or a library user) inits on threads.
#[test]
fn concurrent_inits_give_each_run_its_seeds_weights() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path());
    let spec = train_common::small_spec();
    let weights = || {
        let n = Nets::init(&cfg, &spec, &device());
        let v = |t: Tensor<4>| t.into_data().try_into_vec_as::<f32>().unwrap();
        [v(n.depth.stem.conv.weight.val()), v(n.depth.disp.weight.val()), v(n.pose.enc[0].conv.weight.val()), v(n.pose.head.weight.val())]
    };
    let alone = weights();
    let together: Vec<_> = std::thread::scope(|s| {
        let runs: Vec<_> = (0..4).map(|_| s.spawn(weights)).collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    });
    for (i, w) in together.iter().enumerate() {
        assert!(w == &alone, "run {i} of 4 initialised at once got other weights than its seed's");
    }
}

/// The batch keeps the sources as they were before the turn: they are the
/// sources of the same step without rotation augmentation (the turns are
/// drawn after the flip and the brightness). With `rotation_equivariance`
/// the term is logged and moves PoseNet; without it, it is 0.
#[test]
fn turned_batches_keep_the_unturned_sources_for_the_equivariance_term() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let mut plain_cfg = config(dir.path());
    plain_cfg.rotation_deg = 0.0;
    let mut plain = Trainer::open(plain_cfg, &dir.path().join("plain"), false, device()).unwrap();
    let mut cfg = config(dir.path());
    cfg.loss.rotation_equivariance = 1.0;
    let mut turned = Trainer::open(cfg, &dir.path().join("turned"), false, device()).unwrap();
    let v = |t: Tensor<4>| t.into_data().try_into_vec_as::<f32>().unwrap();
    for step in [0, 5] {
        let (p, t) = (plain.batch(step), turned.batch(step));
        assert!(p.turns.is_none());
        let turns = t.turns.clone().expect("turns of an augmented batch");
        assert_eq!(v(turns.prev_in), v(p.prev_in.clone()), "step {step}: unturned previous frames");
        assert_eq!(v(turns.next_in), v(p.next_in), "step {step}: unturned next frames");
        assert_ne!(v(t.prev_in), v(p.prev_in), "step {step}: the turned frames were not turned");
        assert_eq!(v(turns.prev), v(p.prev.clone()), "step {step}: unturned previous loss images");
        assert_eq!(v(turns.next), v(p.next.clone()), "step {step}: unturned next loss images");
        let angles: Vec<f32> = turns.prev_turn.abs().max_dim(1).into_data().try_into_vec_as::<f32>().unwrap();
        assert!(angles.iter().all(|&a| a > 0.0 && a <= 3f32.to_radians()), "turns {angles:?}");
    }
    let terms = |t: &mut Trainer| {
        let b = t.batch(0);
        compute_losses(&t.nets, &b, &t.config.loss)
    };
    let on = terms(&mut turned).equivariance;
    let grads = on.clone().backward();
    let g: f32 = turned.nets.pose.head.weight.val().grad(&grads).expect("pose head gradient").abs().sum().into_scalar();
    let e: f32 = on.into_scalar();
    assert!(e > 0.0 && e.is_finite() && g > 0.0, "equivariance {e}, gradient at the pose head {g}");
    let mut off = config(dir.path());
    off.loss.rotation_equivariance = 0.0;
    let mut off = Trainer::open(off, &dir.path().join("off"), false, device()).unwrap();
    assert_eq!(terms(&mut off).equivariance.into_scalar::<f32>(), 0.0, "the term is computed with weight 0");
    // With `photometric_on_turned` false the image terms see the unturned
    // sources: the smoothness term (DepthNet on the sources, edge weights from
    // the loss images) is the unaugmented run's, and the equivariance term
    // still trains PoseNet through the turned student. Compared bit for bit,
    // so on one thread (see `resume_reproduces_the_uninterrupted_losses`).
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let smooth = |t: &mut Trainer| pool.install(|| terms(t).smoothness.into_scalar::<f32>());
    let plain_smooth = smooth(&mut plain);
    assert_ne!(smooth(&mut turned), plain_smooth, "turned sources gave the unaugmented smoothness");
    let mut apart = config(dir.path());
    apart.loss.rotation_equivariance = 1.0;
    apart.loss.photometric_on_turned = false;
    let mut apart = Trainer::open(apart, &dir.path().join("apart"), false, device()).unwrap();
    assert_eq!(smooth(&mut apart), plain_smooth, "the image terms saw turned sources");
    let on = terms(&mut apart).equivariance;
    let grads = on.clone().backward();
    let g: f32 = apart.nets.pose.head.weight.val().grad(&grads).expect("pose head gradient").abs().sum().into_scalar();
    assert!(on.into_scalar::<f32>() > 0.0 && g > 0.0, "equivariance without the turned image terms: no gradient");
}

/// With the loss-image gain, a snippet and the same snippet at half the
/// exposure give the same photometric and smoothness terms (both are scaled
/// to the same mean brightness); without it they differ.
#[test]
fn the_gain_makes_the_photometric_term_exposure_invariant() {
    let (_dir, mut t) = fresh_trainer();
    let bright = t.batch(0);
    let mut dark = bright.clone();
    dark.prev = bright.prev.clone() * 0.5;
    dark.target = bright.target.clone() * 0.5;
    dark.next = bright.next.clone() * 0.5;
    let terms = |b: &dpvo_trainer::learn::train::data::Batch, gain: f32| {
        let mut cfg = t.config.loss.clone();
        cfg.gain_target = gain;
        let v = compute_losses(&t.nets, b, &cfg).values();
        (v[1], v[2])
    };
    let (pb, sb) = terms(&bright, 0.45);
    let (pd, sd) = terms(&dark, 0.45);
    assert!((pb - pd).abs() <= 1e-4 * pb.abs() && (sb - sd).abs() <= 1e-4 * sb.abs(), "gain on: {pb} {sb} vs {pd} {sd}");
    let (pb0, _) = terms(&bright, 0.0);
    let (pd0, _) = terms(&dark, 0.0);
    assert!((pb0 - pd0).abs() > 0.05 * pb0.abs(), "gain off: {pb0} vs {pd0}");
}

/// monodepth2's two options in the step. With the auto-mask, a snippet
/// filmed at rest (both sources are the target frame) leaves the
/// photometric term no pixel, so it teaches nothing; without it the same
/// snippet keeps most pixels. The per-pixel minimum counts a target pixel
/// when either source sees it, so it keeps at least the mean of the two
/// sources' shares. With both on, the gradient still reaches both networks.
#[test]
fn the_auto_mask_drops_a_camera_at_rest_and_the_minimum_keeps_either_sources_pixels() {
    let (_dir, mut t) = fresh_trainer();
    let moving = t.batch(0);
    let mut still = moving.clone();
    still.turns = None;
    (still.prev, still.next) = (moving.target.clone(), moving.target.clone());
    (still.prev_in, still.next_in) = (moving.target_in.clone(), moving.target_in.clone());
    let mut cfg = t.config.loss.clone();
    // Shares from separate calls are compared, so on one thread (a pixel at
    // a mask's threshold must not flip between them).
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let terms = |b: &dpvo_trainer::learn::train::data::Batch, cfg: &dpvo_trainer::learn::train::LossConfig| {
        let v = pool.install(|| compute_losses(&t.nets, b, cfg).values());
        (v[1], v[8])
    };
    let (_, kept_plain) = terms(&still, &cfg);
    assert!(kept_plain > 0.5, "without the auto-mask the still snippet keeps {kept_plain}");
    cfg.auto_mask = true;
    assert_eq!(terms(&still, &cfg), (0.0, 0.0), "the auto-mask on a camera at rest");
    let (photo_auto, kept_auto) = terms(&moving, &cfg);
    assert!(photo_auto > 0.0 && kept_auto > 0.0, "a moving snippet keeps pixels: {kept_auto}");
    cfg.auto_mask = false;
    let (_, kept_mean) = terms(&moving, &cfg);
    cfg.photometric_min_over_sources = true;
    let (photo_min, kept_min) = terms(&moving, &cfg);
    assert!(photo_min.is_finite() && photo_min > 0.0);
    assert!(kept_min >= kept_mean, "minimum keeps {kept_min}, the mean {kept_mean}");
    cfg.auto_mask = true;
    let total = compute_losses(&t.nets, &moving, &cfg).total;
    let grads = total.backward();
    let g = |p: &Tensor<4>| -> f32 { p.grad(&grads).expect("gradient").abs().sum().into_scalar() };
    for (name, v) in [("depth disp", g(&t.nets.depth.disp.weight.val())), ("pose head", g(&t.nets.pose.head.weight.val()))] {
        assert!(v.is_finite() && v > 0.0, "{name}: gradient {v}");
    }
}

#[test]
fn twenty_steps_lower_the_loss() {
    let (dir, mut t) = fresh_trainer();
    let s = t.run(StopRule::Steps(20), false, false).unwrap();
    assert_eq!(s.steps, 20);
    let total: Vec<f32> = t.history.iter().map(|r| r[0]).collect();
    let first = total[..4].iter().sum::<f32>() / 4.0;
    let last = total[16..].iter().sum::<f32>() / 4.0;
    assert!(last < first, "loss did not fall: {total:?}");
    let run = dir.path().join("run");
    for f in ["config.json", "losses.csv", "checkpoint.bin", "losses.png", "summary.json"] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(run.join("losses.csv")).unwrap();
    assert!(csv.starts_with("step,total,photometric,smoothness,geometry,cycle_rotation,"));
    assert_eq!(csv.lines().count(), 21);
}

/// Found by the `checkpoint` fuzz target: an optimizer record with a state
/// tensor that names no parameter (one byte of the golden checkpoint's Adam
/// section zeroed, the CRC resealed) made Burn's loader panic in `--resume`.
/// It is an input error naming the checkpoint.
#[test]
fn an_optimizer_tensor_without_a_parameter_is_refused() {
    let run = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/trained-3-steps");
    let (config, spec) = read_run_config(&run).unwrap();
    let mut bytes = std::fs::read(run.join("checkpoint.bin")).unwrap();
    bytes[198_408] = 0;
    let end = bytes.len() - 4;
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&bytes[..end]);
    bytes[end..].copy_from_slice(&crc.to_le_bytes());
    let nets = Nets::init(&config, &spec, &device());
    match restore_checkpoint(nets, adam(&config), &bytes, Path::new("ckpt.bin")) {
        Ok(_) => panic!("a record whose tensor names no parameter was restored"),
        Err(e) => assert!(e.to_string().contains("ckpt.bin") && e.to_string().contains("names no parameter"), "{e}"),
    }
}

/// Batch norm's running statistics of DepthNet's stem and PoseNet's first
/// layer, and those two layers' weights, in that order.
fn stats_and_weights(n: &Nets) -> [(&'static str, Vec<f32>); 6] {
    let s = |r: &RunningState<Tensor<1>>| r.value().into_data().try_into_vec_as::<f32>().unwrap();
    let w = |t: Tensor<4>| t.into_data().try_into_vec_as::<f32>().unwrap();
    let (d, p) = (&n.depth.stem, &n.pose.enc[0]);
    [
        ("DepthNet stem mean", s(&d.bn.running_mean)),
        ("DepthNet stem variance", s(&d.bn.running_var)),
        ("PoseNet conv1 mean", s(&p.bn.running_mean)),
        ("PoseNet conv1 variance", s(&p.bn.running_var)),
        ("DepthNet stem weights", w(d.conv.weight.val())),
        ("PoseNet conv1 weights", w(p.conv.weight.val())),
    ]
}

/// The checkpoint a run ends with holds batch norm's running statistics as
/// validation (and so `best/`) used them, the last step's update included.
/// Burn commits an update only at the next one or when the module is made
/// `valid`: a record of the training networks is one update behind.
#[test]
fn a_checkpoint_holds_the_last_steps_batch_norm_statistics() {
    let (dir, mut t) = fresh_trainer();
    t.run(StopRule::Steps(2), false, false).unwrap();
    let (_, saved) = load_run(&dir.path().join("run"), &Device::flex()).unwrap();
    for ((name, a), (_, b)) in stats_and_weights(&t.nets.valid()).into_iter().zip(stats_and_weights(&saved)) {
        assert!(a.iter().any(|&x| x != 0.0 && x != 1.0), "{name}: untrained");
        assert_eq!(a, b, "{name}: the checkpoint differs from the validated networks");
    }
}

/// Resuming from the last checkpoint gives exactly the losses and the final
/// networks of the uninterrupted run, and a checkpoint with a flipped bit is
/// refused. Burn's CPU backend reduces in parallel with rayon, whose
/// work splitting depends on timing, so bit-exact reproduction holds on one
/// thread: the test runs both in a 1-thread pool (as `RAYON_NUM_THREADS=1`
/// does for `dpvo train`).
#[test]
fn resume_reproduces_the_uninterrupted_losses() {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    pool.install(|| {
        let dir = tempfile::tempdir().unwrap();
        dataset(dir.path());
        let a = dir.path().join("a");
        let b = dir.path().join("b");
        let mut straight = Trainer::open(config(dir.path()), &a, false, device()).unwrap();
        straight.run(StopRule::Steps(6), false, false).unwrap();
        let mut first = Trainer::open(config(dir.path()), &b, false, device()).unwrap();
        first.run(StopRule::Steps(4), false, false).unwrap();
        drop(first);
        // Simulate rows written after the last checkpoint by a run that then died.
        std::fs::OpenOptions::new()
            .append(true)
            .open(b.join("losses.csv"))
            .map(|mut f| {
                use std::io::Write;
                writeln!(f, "4,1,2,3").unwrap();
            })
            .unwrap();
        // A fresh run refuses to overwrite it.
        assert!(Trainer::open(config(dir.path()), &b, false, device()).is_err());
        // A checkpoint with a flipped bit is refused by --resume, naming it.
        let ckpt = b.join("checkpoint.bin");
        let good = std::fs::read(&ckpt).unwrap();
        let mut bad = good.clone();
        bad[good.len() / 3] ^= 0x04;
        std::fs::write(&ckpt, &bad).unwrap();
        let e = Trainer::open(config(dir.path()), &b, true, device()).unwrap_err().to_string();
        assert!(e.contains("checkpoint.bin") && e.contains("CRC-32"), "{e}");
        std::fs::write(&ckpt, &good).unwrap();
        let mut resumed = Trainer::open(config(dir.path()), &b, true, device()).unwrap();
        assert_eq!(resumed.step, 4);
        resumed.run(StopRule::Steps(6), false, false).unwrap();
        let la = std::fs::read_to_string(a.join("losses.csv")).unwrap();
        let lb = std::fs::read_to_string(b.join("losses.csv")).unwrap();
        assert_eq!(la, lb, "resumed losses differ");
        assert_eq!(la.lines().count(), 7);
        // And ends with the same networks, batch norm's statistics included.
        let (_, na) = load_run(&a, &Device::flex()).unwrap();
        let (_, nb) = load_run(&b, &Device::flex()).unwrap();
        for ((name, x), (_, y)) in stats_and_weights(&na).into_iter().zip(stats_and_weights(&nb)) {
            assert_eq!(x, y, "{name}: the resumed run ends with other networks");
        }
    });
}

/// Rotation augmentation re-renders only the two source frames (the target
/// defines the motions), in the loss images and the network inputs alike, and
/// leaves the snippet order, the flip and the brightness as they were.
#[test]
fn rotation_augmentation_turns_only_the_sources() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let (mut plain, mut turned) = (snippet_set(dir.path(), 0.0, 1.0), snippet_set(dir.path(), 4.0, 1.0));
    let device = Device::flex();
    for step in 0..3u64 {
        for k in 0..2 {
            let (a, b) = (plain.sample(step * 2 + k), turned.sample(step * 2 + k));
            assert_eq!((a.snippet, a.flip, a.brightness), (b.snippet, b.flip, b.brightness));
            assert!(a.rotations.is_none() && b.rotations.is_some());
        }
        let (a, b) = (plain.batch(step, 2, &device), turned.batch(step, 2, &device));
        let max_diff = |x: Tensor<4>, y: Tensor<4>| -> f32 { (x - y).abs().max().into_scalar() };
        assert_eq!(max_diff(a.target.clone(), b.target.clone()), 0.0, "the target changed");
        assert_eq!(max_diff(a.target_in.clone(), b.target_in.clone()), 0.0, "the target input changed");
        for (x, y, name) in
            [(a.prev, b.prev, "prev"), (a.next, b.next, "next"), (a.prev_in, b.prev_in, "prev_in"), (a.next_in, b.next_in, "next_in")]
        {
            assert!(max_diff(x, y) > 0.01, "{name} was not turned");
        }
    }
}

/// The snippets of [`dataset`] under `root` with flip probability 0.5,
/// brightness 0.2, turns of up to `deg` degrees on a share `share` of the
/// samples, and seed 5.
fn snippet_set(root: &Path, deg: f64, share: f64) -> dpvo_trainer::learn::train::data::SnippetSet {
    use dpvo_trainer::learn::train::data::{Augmentation, LoadedSequence, SnippetSet};
    let spec = train_common::small_spec();
    let size = (spec.width as u32, spec.height as u32);
    let seqs = ["00", "01"].iter().map(|n| LoadedSequence::load(root, n, size).unwrap()).collect();
    let aug = Augmentation { flip_prob: 0.5, brightness: 0.2, rotation_deg: deg, rotation_share: share };
    SnippetSet::new(seqs, 1, (size.0 as usize, size.1 as usize), 5, aug)
}

/// `rotation_share` turns about that share of the samples, by the turns a
/// share of 1 draws, and leaves the others as filmed (turns of 0), with the
/// same snippets, flips and brightness.
#[test]
fn rotation_share_turns_that_share_of_the_samples() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let (mut all, mut half) = (snippet_set(dir.path(), 4.0, 1.0), snippet_set(dir.path(), 4.0, 0.5));
    let mut turned = 0;
    let n = 400;
    for k in 0..n {
        let (a, h) = (all.sample(k), half.sample(k));
        assert_eq!((a.snippet, a.flip, a.brightness), (h.snippet, h.flip, h.brightness));
        let r = h.rotations.unwrap();
        if r == a.rotations.unwrap() {
            turned += 1;
        } else {
            assert_eq!(r, [[0.0; 3]; 2], "sample {k}: neither its turns nor none");
        }
    }
    assert!((160..=240).contains(&turned), "{turned} of {n} samples turned at a share of 0.5");
    // A sample left unturned keeps its source frames bit for bit.
    let step = (0..n).find(|&k| half.sample(k).rotations == Some([[0.0; 3]; 2])).expect("an unturned sample");
    let b = half.batch(step, 1, &Device::flex());
    let v = |t: Tensor<4>| t.into_data().try_into_vec_as::<f32>().unwrap();
    let turns = b.turns.expect("turns");
    assert_eq!(v(b.prev_in), v(turns.prev_in), "an unturned previous frame changed");
    assert_eq!(v(b.next), v(turns.next), "an unturned next frame changed");
}

/// The float tensors a module visits, in visiting order: the trainable ones
/// only, or all of them (batch norm's running statistics included).
fn floats<M: Module>(m: &M, trainable_only: bool) -> Vec<Vec<f32>> {
    struct Collect(Vec<Vec<f32>>, bool);
    impl burn::module::ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            let v = param.val();
            if !self.1 || v.is_require_grad() {
                self.0.push(v.into_data().try_into_vec_as::<f32>().unwrap());
            }
        }
    }
    let mut c = Collect(Vec::new(), trainable_only);
    m.visit(&mut c);
    c.0
}

/// `freeze_depth` trains PoseNet alone: after two steps DepthNet's
/// parameters and batch-norm running statistics are bit for bit what they
/// were, PoseNet's parameters have moved.
#[test]
fn freeze_depth_updates_only_posenet() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let mut c = config(dir.path());
    c.freeze_depth = true;
    let mut t = Trainer::open(c, &dir.path().join("run"), false, device()).unwrap();
    let (depth0, pose0) = (floats(&t.nets.depth, false), floats(&t.nets.pose, true));
    t.run(StopRule::Steps(2), false, false).unwrap();
    let (depth1, pose1) = (floats(&t.nets.depth, false), floats(&t.nets.pose, true));
    assert!(!depth0.is_empty() && depth0.len() == depth1.len());
    let changed: Vec<(usize, usize)> =
        depth0.iter().zip(&depth1).enumerate().filter(|(_, (a, b))| a != b).map(|(i, (a, _))| (i, a.len())).collect();
    assert!(changed.is_empty(), "DepthNet parameters changed (index, length): {changed:?}");
    let moved = pose0.iter().zip(&pose1).filter(|(a, b)| a != b).count();
    assert!(moved * 2 > pose0.len(), "only {moved} of {} PoseNet parameters moved", pose0.len());
}

/// Largest absolute change between two parameter snapshots.
fn max_change(a: &[Vec<f32>], b: &[Vec<f32>]) -> f32 {
    a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// `lr_milestones`: from the milestone on Adam steps with `lr × lr_gamma`.
/// With a factor of 1e-20 the parameters stop moving after step 2 (changes
/// below 1e-12), while the same steps without the milestone move them;
/// `lr_at` counts the milestones at or before the step.
#[test]
fn lr_milestones_scale_the_steps_after_them() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let mut snapshots = Vec::new();
    for milestones in [vec![2], vec![]] {
        let mut c = config(dir.path());
        c.lr_milestones = milestones.clone();
        c.lr_gamma = 1e-20;
        let run = dir.path().join(format!("run{}", milestones.len()));
        let mut t = Trainer::open(c, &run, false, device()).unwrap();
        t.run(StopRule::Steps(2), false, false).unwrap();
        let at2 = (floats(&t.nets.depth, true), floats(&t.nets.pose, true));
        t.run(StopRule::Steps(4), false, false).unwrap();
        let at4 = (floats(&t.nets.depth, true), floats(&t.nets.pose, true));
        snapshots.push(max_change(&at2.0, &at4.0).max(max_change(&at2.1, &at4.1)));
    }
    assert!(snapshots[0] < 1e-12, "parameters moved by {} after the milestone", snapshots[0]);
    assert!(snapshots[1] > 1e-6, "without the milestone the parameters moved only by {}", snapshots[1]);
    let mut c = config(dir.path());
    c.lr_milestones = vec![3, 5];
    c.lr_gamma = 0.5;
    let lrs: Vec<f64> = [0, 2, 3, 4, 5, 9].iter().map(|&s| c.lr_at(s) / c.lr).collect();
    assert_eq!(lrs, [1.0, 1.0, 0.5, 0.5, 0.25, 0.25]);
    // Decreasing milestones are refused.
    c.lr_milestones = vec![5, 3];
    assert!(Trainer::open(c, &dir.path().join("bad"), false, device()).is_err());
    assert!(!dir.path().join("bad").join("checkpoint.bin").exists());
}

/// `--continue-from`: the new run starts at the source's step with its
/// weights and logs, runs with the patched config (here PoseNet alone), and
/// leaves the source run as it was; a patch with an unknown key, an `--out`
/// that holds a run, and a source without a checkpoint are refused with
/// nothing written.
#[test]
fn continue_from_starts_a_patched_stage_and_leaves_the_source() {
    use dpvo_trainer::learn::train::config::apply_config_file;
    use dpvo_trainer::learn::train::continuation;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    pool.install(|| {
        let dir = tempfile::tempdir().unwrap();
        dataset(dir.path());
        let src = dir.path().join("src");
        let cfg = config(dir.path());
        // The settings of `dpvo train --continue-from src --config FILE`.
        let patched = |file: &Path| {
            let file = file.to_path_buf();
            move |c| apply_config_file(c, &file)
        };
        let mut first = Trainer::open(cfg.clone(), &src, false, device()).unwrap();
        first.run(StopRule::Steps(2), false, false).unwrap();
        drop(first);
        // The source as a run written before the last loss term existed.
        let csv = std::fs::read_to_string(src.join("losses.csv")).unwrap();
        let (header, rows) = csv.split_once('\n').unwrap();
        let old_header = header.rsplit_once(',').unwrap().0;
        std::fs::write(src.join("losses.csv"), format!("{old_header}\n{rows}")).unwrap();
        let snapshot = |d: &Path| ["config.json", "checkpoint.bin", "losses.csv"].map(|f| std::fs::read(d.join(f)).unwrap());
        let before = snapshot(&src);

        let bad = dir.path().join("bad.json");
        std::fs::write(&bad, r#"{"freeze_depth": true, "no_such_key": 1}"#).unwrap();
        let e = continuation::prepare(&src, &dir.path().join("never"), patched(&bad)).unwrap_err();
        assert!(e.to_string().contains("no_such_key"), "{e}");
        assert!(!dir.path().join("never").exists(), "a refused continuation wrote files");
        assert!(continuation::prepare(&dir.path().join("none"), &dir.path().join("never"), Ok).is_err());

        let patch = dir.path().join("stage2.json");
        std::fs::write(&patch, r#"{"freeze_depth": true, "loss": {"cycle_rotation": 0.0}}"#).unwrap();
        let out = dir.path().join("stage2");
        let new = continuation::prepare(&src, &out, patched(&patch)).unwrap();
        assert!(new.freeze_depth && new.loss.cycle_rotation == 0.0);
        assert!(continuation::prepare(&src, &out, patched(&patch)).is_err(), "a second prepare overwrote the new run");
        let mut stage = Trainer::open(cfg, &out, true, device()).unwrap();
        assert_eq!(stage.step, 2);
        assert!(stage.config.freeze_depth);
        let depth_before = floats(&stage.nets.depth, false);
        stage.run(StopRule::Steps(4), false, false).unwrap();
        assert!(floats(&stage.nets.depth, false) == depth_before, "DepthNet moved in a freeze_depth stage");
        let losses = std::fs::read_to_string(out.join("losses.csv")).unwrap();
        assert_eq!(losses.lines().count(), 5, "steps 0-3 after the header:\n{losses}");
        assert_eq!(losses.lines().next(), Some(header), "the continued run's header lacks the new term");
        assert!(snapshot(&src) == before, "the source run changed");
    });
}

/// `loss.smoothness_order` picks the smoothness term the step logs (2: the
/// second-order one, which differs from the first-order one on the same
/// weights and batch), and an order other than 1 or 2 is refused by name.
#[test]
fn smoothness_order_selects_the_term_and_is_checked() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let smoothness_at_step_0 = |order: u8, run: &str| {
        let mut c = config(dir.path());
        c.loss.smoothness_order = order;
        let mut t = Trainer::open(c, &dir.path().join(run), false, device()).unwrap();
        t.run(StopRule::Steps(1), false, false).unwrap();
        t.history[0][2]
    };
    let (first, second) = (smoothness_at_step_0(1, "first"), smoothness_at_step_0(2, "second"));
    assert!(first > 0.0 && second > 0.0 && (first - second).abs() > 1e-3 * first, "{first} vs {second}");
    let mut c = config(dir.path());
    c.loss.smoothness_order = 3;
    let err = Trainer::open(c, &dir.path().join("third"), false, device()).unwrap_err().to_string();
    assert!(err.contains("smoothness_order"), "{err}");
}

/// `loss.coarse_depth_levels` trains the coarse heads through the
/// photometric and smoothness terms (their weights get a gradient, and the
/// photometric term differs from the one without them on the same exported
/// weights); the geometry term stays the exported head's; more than 4
/// levels is refused by name; a run's own checkpoint loads back with them.
#[test]
fn coarse_depth_levels_train_the_coarse_heads() {
    let dir = tempfile::tempdir().unwrap();
    dataset(dir.path());
    let mut c = config(dir.path());
    c.loss.geometry = 0.5;
    let mut plain = Trainer::open(c.clone(), &dir.path().join("plain"), false, device()).unwrap();
    c.loss.coarse_depth_levels = 2;
    let mut multi = Trainer::open(c.clone(), &dir.path().join("multi"), false, device()).unwrap();
    assert_eq!(multi.nets.depth.coarse.len(), 2);
    let batch = plain.batch(0);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let (p, m) =
        pool.install(|| (compute_losses(&plain.nets, &batch, &plain.config.loss), compute_losses(&multi.nets, &batch, &multi.config.loss)));
    let (pv, mv) = (p.values(), m.values());
    assert!(pv[3] == mv[3], "geometry: {} vs {}", pv[3], mv[3]);
    assert!((pv[1] - mv[1]).abs() > 1e-6 * pv[1], "photometric unchanged by the coarse heads: {}", pv[1]);
    let grads = m.total.backward();
    for (i, head) in multi.nets.depth.coarse.iter().enumerate() {
        let g: f32 = head.weight.val().grad(&grads).expect("gradient").abs().sum().into_scalar();
        assert!(g.is_finite() && g > 0.0, "coarse head {i}: gradient {g}");
    }
    multi.run(StopRule::Steps(3), false, false).unwrap();
    let (cfg, nets) = dpvo_trainer::learn::train::load_run(&dir.path().join("multi"), &Device::flex()).unwrap();
    assert_eq!((cfg.loss.coarse_depth_levels, nets.depth.coarse.len()), (2, 2));
    c.loss.coarse_depth_levels = 5;
    let err = Trainer::open(c, &dir.path().join("five"), false, device()).unwrap_err().to_string();
    assert!(err.contains("coarse_depth_levels"), "{err}");
}
