//! Inverse warping and the rotation parameterisation.

use burn::tensor::{Device, Distribution, Tensor};
use dpvo_trainer::learn::warp::{inverse_warp, so3_exp, BatchCamera, Camera};

fn cam() -> Camera {
    Camera { fx: 40.0, fy: 40.0, cx: 32.0, cy: 16.0 }
}

#[test]
fn identity_pose_and_constant_depth_return_the_image() {
    let device = Device::flex();
    let img = Tensor::<4>::random([2, 3, 32, 64], Distribution::Default, &device);
    let depth = Tensor::<4>::full([2, 1, 32, 64], 5.0, &device);
    let rot = so3_exp(Tensor::zeros([2, 3], &device));
    let t = Tensor::<4>::zeros([2, 3, 1, 1], &device);
    let w = inverse_warp(img.clone(), depth, rot, t, &BatchCamera::new(&[cam(), cam()], &device));
    let err: f32 = (w.sampled - img).abs().max().into_scalar();
    assert!(err < 1e-4, "identity warp differs by {err}");
    let inside: f32 = w.in_view.min().into_scalar();
    assert_eq!(inside, 1.0);
    let z: f32 = (w.projected_depth - 5.0).abs().max().into_scalar();
    assert!(z < 1e-5);
}

#[test]
fn sideways_translation_shifts_by_fx_t_over_z() {
    // X_s = X_t + t with t = (z/fx, 0, 0): every pixel moves one column to the right
    // in the source, so the warped image at u reads the source at u + 1.
    let device = Device::flex();
    let cols: Vec<f32> = (0..32 * 64).map(|i| (i % 64) as f32).collect();
    let img = Tensor::<1>::from_floats(cols.as_slice(), &device).reshape([1, 1, 32, 64]);
    let z = 4.0;
    let depth = Tensor::<4>::full([1, 1, 32, 64], z, &device);
    let t = Tensor::<1>::from_floats([z / 40.0, 0.0, 0.0], &device).reshape([1, 3, 1, 1]);
    let rot = so3_exp(Tensor::zeros([1, 3], &device));
    let w = inverse_warp(img, depth, rot, t, &BatchCamera::new(&[cam()], &device));
    let v: Vec<f32> = w.sampled.into_data().try_into_vec_as::<f32>().unwrap();
    let in_view: Vec<f32> = w.in_view.into_data().try_into_vec_as::<f32>().unwrap();
    for u in 0..63 {
        assert!((v[5 * 64 + u] - (u as f32 + 1.0)).abs() < 1e-3, "column {u}: {}", v[5 * 64 + u]);
    }
    // The last column projects to 64.5, outside the image.
    assert_eq!(in_view[5 * 64 + 63], 0.0);
    assert_eq!(in_view[5 * 64 + 62], 1.0);
}

#[test]
fn so3_exp_matches_rodrigues() {
    let device = Device::flex();
    let r = [0.3f32, -0.2, 0.5];
    let m: Vec<f32> = so3_exp(Tensor::<1>::from_floats(r, &device).reshape([1, 3])).into_data().try_into_vec_as::<f32>().unwrap();
    let expect = nalgebra::Rotation3::new(nalgebra::Vector3::new(r[0] as f64, r[1] as f64, r[2] as f64));
    for i in 0..3 {
        for j in 0..3 {
            assert!((m[3 * i + j] as f64 - expect[(i, j)]).abs() < 1e-6);
        }
    }
    let zero: Vec<f32> = so3_exp(Tensor::zeros([1, 3], &device)).into_data().try_into_vec_as::<f32>().unwrap();
    assert_eq!(zero, vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
}

#[test]
fn flipping_mirrors_the_principal_point() {
    let c = Camera { fx: 40.0, fy: 40.0, cx: 30.0, cy: 16.0 }.flipped(64);
    assert_eq!(c.cx, 34.0);
    let k = dpvo_trainer::datasets::IndexIntrinsics::kitti_like(64, 32);
    let c = Camera::from_index_intrinsics(&k);
    assert_eq!((c.cx, c.cy), (32.0, 16.0));
}
