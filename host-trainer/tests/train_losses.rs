//! Each loss on hand-built inputs.

use burn::tensor::{Device, Distribution, Tensor};
use dpvo_trainer::learn::loss::{
    auto_mask, box_blur, constant_velocity_consistency, cycle_consistency, depth_diff, min_over_sources, occlusion_mask, photometric_error,
    residual_prior, rotation_equivariance, smoothness, smoothness_second_order, ssim, step_length_consistency,
};
use dpvo_trainer::learn::warp::{inverse_warp, so3_exp, BatchCamera, Camera};

fn scalar(t: Tensor<1>) -> f32 {
    t.into_scalar()
}

#[test]
fn ssim_of_an_image_with_itself_is_one() {
    let device = Device::flex();
    let x = Tensor::<4>::random([2, 3, 16, 24], Distribution::Default, &device);
    let s = ssim(x.clone(), x.clone());
    let err: f32 = (s - 1.0).abs().max().into_scalar();
    assert!(err < 1e-5, "SSIM(x, x) off by {err}");
    let pe: f32 = photometric_error(x.clone(), x.clone(), 0.85).max().into_scalar();
    assert!(pe < 1e-6);
    let y = Tensor::<4>::random([2, 3, 16, 24], Distribution::Default, &device);
    let s2: f32 = ssim(x, y).mean().into_scalar();
    assert!(s2 < 0.5, "SSIM of independent noise {s2}");
}

#[test]
fn occlusion_mask_marks_a_known_occluded_patch() {
    // The target sees a wall at 10 m; in the source an object at 2 m covers
    // rows 8..16, columns 20..40. With the identity motion the wall's points
    // project onto the object's pixels there: occluded.
    let device = Device::flex();
    let (h, w) = (32, 64);
    let cam = Camera { fx: 40.0, fy: 40.0, cx: 32.0, cy: 16.0 };
    let d_t = Tensor::<4>::full([1, 1, h, w], 10.0, &device);
    let mut src = vec![10.0f32; h * w];
    for y in 8..16 {
        for x in 20..40 {
            src[y * w + x] = 2.0;
        }
    }
    let d_s = Tensor::<1>::from_floats(src.as_slice(), &device).reshape([1, 1, h, w]);
    let rot = so3_exp(Tensor::zeros([1, 3], &device));
    let warped = inverse_warp(d_s, d_t, rot, Tensor::zeros([1, 3, 1, 1], &device), &BatchCamera::new(&[cam], &device));
    let mask: Vec<f32> = occlusion_mask(warped.projected_depth, warped.sampled, 0.15).into_data().try_into_vec_as::<f32>().unwrap();
    for y in 0..h {
        for x in 0..w {
            let occluded = (8..16).contains(&y) && (20..40).contains(&x);
            assert_eq!(mask[y * w + x], if occluded { 0.0 } else { 1.0 }, "pixel ({x}, {y})");
        }
    }
    // A surface slightly in front or behind (within d_n) is kept: symmetric.
    let a = Tensor::<4>::full([1, 1, 2, 2], 10.0, &device);
    let near = occlusion_mask(a.clone(), Tensor::full([1, 1, 2, 2], 9.0, &device), 0.15).min().into_scalar();
    let far = occlusion_mask(a, Tensor::full([1, 1, 2, 2], 11.0, &device), 0.15).min().into_scalar();
    assert_eq!((near, far), (1.0f32, 1.0f32));
}

#[test]
fn depth_diff_of_consistent_depths_is_zero() {
    let device = Device::flex();
    let d = Tensor::<4>::random([2, 1, 8, 8], Distribution::Uniform(0.5, 50.0), &device);
    assert_eq!(depth_diff(d.clone(), d.clone()).abs().max().into_scalar::<f32>(), 0.0);
    let v: f32 = depth_diff(Tensor::full([1, 1, 1, 1], 3.0, &device), Tensor::full([1, 1, 1, 1], 1.0, &device)).into_scalar();
    assert!((v - 0.5).abs() < 1e-6);
}

#[test]
fn cycle_loss_of_exactly_inverse_motions_is_zero() {
    let device = Device::flex();
    let r = nalgebra::Vector3::new(0.05f64, -0.02, 0.03);
    let t = nalgebra::Vector3::new(0.3f64, 0.1, 1.2);
    let rot = nalgebra::Rotation3::new(r);
    let r_bw = rot.inverse().scaled_axis();
    let t_bw = -(rot.inverse() * t);
    let v = |x: nalgebra::Vector3<f64>| Tensor::<1>::from_floats([x[0] as f32, x[1] as f32, x[2] as f32], &device);
    let (h, w) = (4, 6);
    let t_fw = v(t).reshape([1, 3, 1, 1]).expand([1, 3, h, w]);
    let t_bw_field = v(t_bw).reshape([1, 3, 1, 1]).expand([1, 3, h, w]);
    let mask = Tensor::<4>::ones([1, 1, h, w], &device);
    let (cr, ct) = cycle_consistency(v(r).reshape([1, 3]), t_fw.clone(), v(r_bw).reshape([1, 3]), t_bw_field, mask.clone());
    assert!(scalar(cr) < 1e-6 && scalar(ct) < 1e-6);
    // Not inverse: clearly positive.
    let (cr, ct) = cycle_consistency(v(r).reshape([1, 3]), t_fw.clone(), v(r).reshape([1, 3]), t_fw, mask);
    assert!(scalar(cr) > 0.1 && scalar(ct) > 0.1);
}

#[test]
fn smoothness_and_residual_prior_vanish_on_constant_maps() {
    let device = Device::flex();
    let img = Tensor::<4>::random([1, 3, 8, 8], Distribution::Default, &device);
    assert!(scalar(smoothness(Tensor::full([1, 1, 8, 8], 0.3, &device), img.clone())) < 1e-7);
    let ramp: Vec<f32> = (0..64).map(|i| 1.0 + (i % 8) as f32).collect();
    let disp = Tensor::<1>::from_floats(ramp.as_slice(), &device).reshape([1, 1, 8, 8]);
    assert!(scalar(smoothness(disp, img)) > 0.05);
    let (sp, sm) = residual_prior(Tensor::zeros([1, 3, 8, 8], &device));
    assert_eq!((scalar(sp), scalar(sm)), (0.0, 0.0));
}

fn map(v: [f32; 4], device: &Device) -> Tensor<4> {
    Tensor::<1>::from_floats(v, device).reshape([1, 1, 2, 2])
}

fn values(t: Tensor<4>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().unwrap()
}

/// Four pixels: both sources see the first two, only `a` the third, neither
/// the fourth. The error is the smaller one where both count, `a`'s where
/// only it does, and nothing where neither does; the gradient reaches only
/// the chosen source.
#[test]
fn min_over_sources_takes_the_smaller_error_of_the_sources_that_see_the_pixel() {
    let device = Device::flex().autodiff();
    let a = map([0.2, 0.7, 0.9, 0.1], &device).require_grad();
    let b = map([0.5, 0.3, 0.05, 0.05], &device).require_grad();
    let (err, mask) = min_over_sources(a.clone(), map([1.0, 1.0, 1.0, 0.0], &device), b.clone(), map([1.0, 1.0, 0.0, 0.0], &device));
    assert_eq!(values(mask), vec![1.0, 1.0, 1.0, 0.0]);
    let e = values(err.clone());
    for (got, want) in e.iter().zip([0.2, 0.3, 0.9, 0.0]) {
        assert!((got - want).abs() < 1e-6, "{e:?}");
    }
    let grads = err.sum().backward();
    assert_eq!(values(a.grad(&grads).unwrap().into()), vec![1.0, 0.0, 1.0, 0.0]);
    assert_eq!(values(b.grad(&grads).unwrap().into()), vec![0.0, 1.0, 0.0, 0.0]);
}

/// The auto-mask keeps a pixel only where the warp explains it strictly
/// better than the unwarped source; a tie (a camera at rest) is dropped.
#[test]
fn auto_mask_keeps_only_pixels_the_warp_explains_better() {
    let device = Device::flex();
    let warped = map([0.1, 0.4, 0.3, 0.0], &device);
    let identity = map([0.2, 0.2, 0.3, 0.0], &device);
    assert_eq!(values(auto_mask(warped, identity)), vec![1.0, 0.0, 0.0, 0.0]);
}

#[test]
fn box_blur_is_the_mean_over_the_window_clipped_to_the_image() {
    let device = Device::flex();
    // Windows inside the image, wider than it, and one-pixel rows and columns.
    for (h, w, k) in [(7usize, 9usize, 5usize), (5, 7, 3), (1, 9, 3), (8, 1, 5), (3, 3, 7)] {
        let x = Tensor::<4>::random([2, 1, h, w], Distribution::Default, &device);
        let v: Vec<f32> = x.clone().into_data().try_into_vec_as::<f32>().unwrap();
        let got: Vec<f32> = box_blur(x, k).into_data().try_into_vec_as::<f32>().unwrap();
        assert_eq!(got.len(), 2 * h * w, "same shape");
        let r = (k / 2) as isize;
        for p in 0..2 {
            let (v, got) = (&v[p * h * w..(p + 1) * h * w], &got[p * h * w..(p + 1) * h * w]);
            for y in 0..h as isize {
                for xx in 0..w as isize {
                    let (mut sum, mut n) = (0f64, 0);
                    for dy in -r..=r {
                        for dx in -r..=r {
                            let (yy, xq) = (y + dy, xx + dx);
                            if (0..h as isize).contains(&yy) && (0..w as isize).contains(&xq) {
                                sum += v[yy as usize * w + xq as usize] as f64;
                                n += 1;
                            }
                        }
                    }
                    let want = sum / n as f64;
                    let g = got[y as usize * w + xx as usize] as f64;
                    assert!((g - want).abs() < 1e-5, "{h}x{w} k{k} ({y}, {xx}): {g} vs {want}");
                }
            }
        }
    }
}

/// Rotations that turn with the source camera, `R_a·R`, cost nothing; an
/// answer that ignores the turn costs about the turn's angle (radians),
/// whatever its axis; the inverse composition `R·R_a` costs about the angle
/// of its commutator (small, but not 0).
#[test]
fn rotation_equivariance_is_zero_for_turned_rotations_and_the_turn_otherwise() {
    use nalgebra::{Rotation3, Vector3};
    let device = Device::flex();
    let turns = [[0.01f64, -0.07, 0.02], [-0.02, 0.05, 0.0], [0.0, 0.0, 0.0]];
    let rots = [[0.003f64, 0.04, -0.01], [0.0, -0.02, 0.005], [0.01, 0.02, 0.0]];
    let compose = |first_turn: bool| -> Vec<f32> {
        let mut v = Vec::new();
        for (a, r) in turns.iter().zip(&rots) {
            let (ra, rr) = (Rotation3::from_scaled_axis(Vector3::from(*a)), Rotation3::from_scaled_axis(Vector3::from(*r)));
            let c = if first_turn { ra * rr } else { rr * ra };
            v.extend(c.scaled_axis().iter().map(|&x| x as f32));
        }
        v
    };
    let t2 = |v: Vec<f32>| Tensor::<1>::from_floats(v.as_slice(), &device).reshape([3, 3]);
    let flat = |a: &[[f64; 3]; 3]| a.iter().flatten().map(|&v| v as f32).collect::<Vec<_>>();
    let (a, r) = (t2(flat(&turns)), t2(flat(&rots)));
    let exact = scalar(rotation_equivariance(a.clone(), r.clone(), t2(compose(true))));
    assert!(exact.abs() < 1e-5, "turned rotations cost {exact}");
    let ignored = scalar(rotation_equivariance(a.clone(), r.clone(), r.clone()));
    let angle = turns.iter().map(|v| Vector3::from(*v).norm()).sum::<f64>() / 3.0;
    assert!((ignored as f64 - angle).abs() < 0.02 * angle, "ignoring the turn cost {ignored}, the mean angle is {angle}");
    let swapped = scalar(rotation_equivariance(a, r, t2(compose(false))));
    assert!(swapped > 1e-4 && swapped < 0.1 * angle as f32, "R·R_a instead of R_a·R cost {swapped}");
}

/// The disparity of a plane, `1/Z = a·x + b·y + c`, over a flat grey image:
/// the second-order term is zero on it (the first-order one is not), and a
/// kink in the disparity costs it something, less where an image edge runs
/// along the kink.
#[test]
fn second_order_smoothness_is_zero_on_planes_and_relaxed_at_edges() {
    let device = Device::flex();
    let (h, w) = (8usize, 12usize);
    let grey = Tensor::<4>::full([1, 3, h, w], 0.5, &device);
    let map = |f: &dyn Fn(usize, usize) -> f32| {
        let v: Vec<f32> = (0..h * w).map(|i| f(i / w, i % w)).collect();
        Tensor::<1>::from_floats(v.as_slice(), &device).reshape([1, 1, h, w])
    };
    let plane = map(&|y, x| 0.2 + 0.05 * x as f32 + 0.02 * y as f32);
    assert!(scalar(smoothness_second_order(plane.clone(), grey.clone())) < 1e-6);
    assert!(scalar(smoothness(plane, grey.clone())) > 0.01);
    let kink = map(&|_, x| 0.2 + 0.1 * (x as f32 - 5.5).abs());
    let flat_cost = scalar(smoothness_second_order(kink.clone(), grey));
    assert!(flat_cost > 0.01, "{flat_cost}");
    let edge = map(&|_, x| if x < 6 { 0.1 } else { 0.9 }).expand([1, 3, h, w]);
    let edge_cost = scalar(smoothness_second_order(kink, edge));
    assert!(edge_cost < 0.8 * flat_cost, "{edge_cost} vs {flat_cost}");
}

/// `v` as a `[len / 3, 3]` tensor: one translation a row.
fn rows3(device: &Device, v: &[f32]) -> Tensor<2> {
    Tensor::<1>::from_floats(v, device).reshape([v.len() / 3, 3])
}

/// Two steps of one length cost nothing whatever their directions; the cost
/// is `|‖a‖ − ‖b‖| / (‖a‖ + ‖b‖)` per sample (lengths 1 and 3: 0.5), the same
/// at any common scale, and about 1 when one step vanishes; its gradient
/// shortens the longer step.
#[test]
fn step_length_consistency_charges_the_relative_difference_of_the_two_steps() {
    let device = Device::flex();
    let same =
        scalar(step_length_consistency(rows3(&device, &[0.0, 0.0, 1.5, 0.3, 0.0, -0.4]), rows3(&device, &[0.9, 0.0, -1.2, 0.0, 0.5, 0.0])));
    assert!(same.abs() < 1e-6, "equal lengths cost {same}");
    let one_three = scalar(step_length_consistency(rows3(&device, &[0.0, 0.0, 1.0]), rows3(&device, &[0.0, 3.0, 0.0])));
    assert!((one_three - 0.5).abs() < 1e-6, "lengths 1 and 3 cost {one_three}");
    let scaled = scalar(step_length_consistency(rows3(&device, &[0.0, 0.0, 0.01]), rows3(&device, &[0.0, 0.03, 0.0])));
    assert!((scaled - 0.5).abs() < 1e-5, "lengths 0.01 and 0.03 cost {scaled}");
    let vanished = scalar(step_length_consistency(rows3(&device, &[0.0, 0.0, 0.0]), rows3(&device, &[1.0, 0.0, 0.0])));
    assert!((vanished - 1.0).abs() < 1e-5, "a vanished step costs {vanished}");
    let ad = device.autodiff();
    let long = Tensor::<1>::from_floats([0.0f32, 0.0, 2.0].as_slice(), &ad).reshape([1, 3]).require_grad();
    let short = Tensor::<1>::from_floats([0.0f32, 1.0, 0.0].as_slice(), &ad).reshape([1, 3]);
    let g = step_length_consistency(long.clone(), short).backward();
    let dz: Vec<f32> = long.grad(&g).expect("gradient").into_data().try_into_vec_as::<f32>().unwrap();
    assert!(dz[2] > 0.0 && dz[0] == 0.0 && dz[1] == 0.0, "gradient on the longer step {dz:?}");
}

/// Opposite steps of one length cost nothing; steps of one direction cost 1
/// however long (the flip that [`step_length_consistency`] lets through);
/// lengths 1 and 3 opposite cost 0.5, as the length term does; the cost is
/// the same at any common scale; at the flip its gradient is not zero, and
/// it moves both steps' sum, not their difference.
#[test]
fn constant_velocity_consistency_charges_steps_that_are_not_opposite() {
    let device = Device::flex();
    let opposite = scalar(constant_velocity_consistency(
        rows3(&device, &[0.1, 0.0, 1.5, 0.3, 0.0, -0.4]),
        rows3(&device, &[-0.1, 0.0, -1.5, -0.3, 0.0, 0.4]),
    ));
    assert!(opposite.abs() < 1e-5, "opposite steps cost {opposite}");
    let flipped = scalar(constant_velocity_consistency(rows3(&device, &[0.0, 0.0, 1.0]), rows3(&device, &[0.0, 0.0, 1.0])));
    assert!((flipped - 1.0).abs() < 1e-5, "steps of one direction cost {flipped}");
    let length_only = scalar(step_length_consistency(rows3(&device, &[0.0, 0.0, 1.0]), rows3(&device, &[0.0, 0.0, 1.0])));
    assert!(length_only.abs() < 1e-6, "the length term charges the flip {length_only}");
    let one_three = scalar(constant_velocity_consistency(rows3(&device, &[0.0, 0.0, 1.0]), rows3(&device, &[0.0, 0.0, -3.0])));
    assert!((one_three - 0.5).abs() < 1e-5, "opposite lengths 1 and 3 cost {one_three}");
    let scaled = scalar(constant_velocity_consistency(rows3(&device, &[0.0, 0.0, 0.01]), rows3(&device, &[0.0, 0.03, 0.0])));
    let unscaled = scalar(constant_velocity_consistency(rows3(&device, &[0.0, 0.0, 1.0]), rows3(&device, &[0.0, 3.0, 0.0])));
    assert!((scaled - unscaled).abs() < 1e-4, "scale 0.01 costs {scaled}, scale 1 {unscaled}");
    let ad = device.autodiff();
    let a = Tensor::<1>::from_floats([0.0f32, 0.0, 1.0].as_slice(), &ad).reshape([1, 3]).require_grad();
    let b = Tensor::<1>::from_floats([0.0f32, 0.0, 1.0].as_slice(), &ad).reshape([1, 3]).require_grad();
    let g = constant_velocity_consistency(a.clone(), b.clone()).backward();
    let grad = |t: &Tensor<2>| -> Vec<f32> { t.grad(&g).expect("gradient").into_data().try_into_vec_as::<f32>().unwrap() };
    let (da, db) = (grad(&a), grad(&b));
    assert!((da[2] - 0.5).abs() < 1e-5 && da[0] == 0.0 && da[1] == 0.0, "gradient at the flip {da:?}");
    assert_eq!(da, db, "the gradient moves the difference of the steps");
}
