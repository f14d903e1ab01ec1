//! The Burn models mirror the core's programs: same layers, names, order and
//! (after folding batch norm) the same tensor shapes.

mod train_common;

use burn::tensor::{Device, Tensor};
use dpvo_core::graph::{Net, Program};
use dpvo_core::spec::Preset;
use dpvo_core::NetSpec;
use dpvo_trainer::learn::model::{check_against_program, folded_tensors, DepthNet, ModelInit, PoseNet};

#[test]
fn tiny_models_match_the_core_programs() {
    let device = Device::flex();
    let spec = NetSpec::preset(Preset::Tiny);
    let depth = DepthNet::new(&spec, &device);
    let pose = PoseNet::new(&spec, &device);
    let dp = Program::build(&spec, Net::Depth).unwrap();
    let pp = Program::build(&spec, Net::Pose).unwrap();
    check_against_program(&folded_tensors(&depth.export_layers()), &dp).unwrap();
    check_against_program(&folded_tensors(&pose.export_layers()), &pp).unwrap();
    // Stem, then layer1.0.conv1, then layer1.0.conv2: the core's order.
    assert_eq!(depth.export_layers()[2].name, "depth.enc.layer1.0.conv2");
    // Without DE modules and without the residual field the programs shrink alike.
    let mut bare = spec;
    bare.de_modules = false;
    bare.residual_field = false;
    let depth = DepthNet::new(&bare, &device);
    let pose = PoseNet::new(&bare, &device);
    check_against_program(&folded_tensors(&depth.export_layers()), &Program::build(&bare, Net::Depth).unwrap()).unwrap();
    check_against_program(&folded_tensors(&pose.export_layers()), &Program::build(&bare, Net::Pose).unwrap()).unwrap();
}

#[test]
fn forward_shapes_and_positive_depth() {
    let device = Device::flex();
    let spec = train_common::small_spec();
    let depth = DepthNet::new(&spec, &device);
    let pose = PoseNet::new(&spec, &device);
    let x = Tensor::<4>::random([2, 3, 32, 64], burn::tensor::Distribution::Default, &device);
    let d = depth.forward_images(x.clone());
    assert_eq!(d.dims(), [2, 1, 32, 64]);
    let min: f32 = d.min().into_scalar();
    assert!(min >= spec.depth_offset, "depth {min} below the offset");
    let o = pose.forward_images(x.clone(), x.clone(), x, true);
    assert_eq!(o.rotation.dims(), [2, 2, 3]);
    assert_eq!(o.translation_field(1).dims(), [2, 3, 32, 64]);
    // Small initial motion.
    let r: f32 = o.rotation.abs().max().into_scalar();
    let t: f32 = o.translation.abs().max().into_scalar();
    assert!(r < 0.05 && t < 0.05, "initial motion r {r} t {t}");
}

#[test]
fn folding_batch_norm_and_scales_reproduces_the_inference_output() {
    // The folded head must give the same motion as the module in inference mode.
    let device = Device::flex();
    let spec = train_common::small_spec();
    let pose = PoseNet::new(&spec, &device);
    let layers = pose.export_layers();
    let head = layers.iter().find(|l| l.name == "pose.head").unwrap().fold();
    assert_eq!(head.weight_dims, vec![12, 8, 1, 1]);
    let s = (pose.rot_log_scale.val().exp().into_scalar::<f32>(), pose.trans_log_scale.val().exp().into_scalar::<f32>());
    let raw: Vec<f32> = pose.head.weight.val().into_data().try_into_vec_as::<f32>().unwrap();
    for c in 0..12 {
        let f = if (c / 3) % 2 == 0 { s.0 } else { s.1 };
        for i in 0..8 {
            assert!((head.weight[c * 8 + i] - raw[c * 8 + i] * f).abs() <= 1e-7 * raw[c * 8 + i].abs().max(1.0));
        }
    }
}

/// `init.rotation_scale` sets the initial r0 scale alone; 0 leaves it at
/// `motion_scale` like t0's.
#[test]
fn rotation_scale_sets_the_initial_rotation_scale_alone() {
    let device = Device::flex();
    let spec = NetSpec::preset(Preset::Tiny);
    let scales = |init: &ModelInit| {
        let p = PoseNet::with_init(&spec, init, &device);
        let v = |t: Tensor<1>| -> f32 { t.exp().into_scalar() };
        (v(p.rot_log_scale.val()), v(p.trans_log_scale.val()))
    };
    let default = ModelInit::default();
    let (r, t) = scales(&default);
    assert!((r - default.motion_scale).abs() < 1e-6 && (t - default.motion_scale).abs() < 1e-6, "default scales {r}, {t}");
    let (r, t) = scales(&ModelInit { rotation_scale: 0.03, ..default });
    assert!((r - 0.03).abs() < 1e-6, "rotation scale {r}");
    assert!((t - default.motion_scale).abs() < 1e-6, "translation scale {t} moved");
}

/// Coarse depth heads are training-only: the exported layers and the
/// exported head's depth are those of the same net without them, and each
/// coarse head gives a positive depth at the input's resolution.
#[test]
fn coarse_depth_heads_leave_the_exported_net_as_it_is() {
    let device = Device::flex();
    let spec = train_common::small_spec();
    let init = ModelInit::default();
    let plain = DepthNet::new(&spec, &device);
    let layers = plain.export_layers().len();
    let x = Tensor::<4>::random([2, 3, 32, 64], burn::tensor::Distribution::Default, &device);
    let before: Vec<f32> = plain.forward_images(x.clone()).into_data().try_into_vec_as().unwrap();
    let multi = plain.with_coarse_heads(3, &init, &device);
    assert_eq!(multi.coarse.len(), 3);
    assert_eq!(multi.export_layers().len(), layers, "coarse heads reached the export");
    let after: Vec<f32> = multi.forward_images(x.clone()).into_data().try_into_vec_as().unwrap();
    assert!(before == after, "the exported head's depth changed");
    let all = multi.forward_images_all_levels(x);
    assert_eq!(all.len(), 4);
    let full: Vec<f32> = all[0].clone().into_data().try_into_vec_as().unwrap();
    assert!(full == before, "level 0 is not the exported head");
    for (i, d) in all.iter().enumerate().skip(1) {
        assert_eq!(d.dims(), [2, 1, 32, 64], "level {i}");
        let min: f32 = d.clone().min().into_scalar();
        assert!(min >= spec.depth_offset, "level {i}: depth {min} below the offset");
    }
    // At most four levels below full resolution exist.
    assert_eq!(DepthNet::new(&spec, &device).with_coarse_heads(9, &init, &device).coarse.len(), 4);
}
