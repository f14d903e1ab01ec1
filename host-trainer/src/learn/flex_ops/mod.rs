//! Hand-written CPU kernels for the training operations that Burn's Flex
//! backend runs slowest, registered through Burn's backend extension with
//! their own backward passes (`bench/README.md`, "Training step", has the
//! profile that chose them).
//!
//! - [`box_mean`]: the `k×k` mean over the window's pixels inside the image
//!   (SSIM's statistics, the blurred photometric levels). Flex's
//!   `avg_pool2d` walks every window element by element; this is two
//!   separable passes over contiguous rows ([`box_mean`](self::box_mean)).
//! - [`grid_sample_border`]: bilinear sampling with border padding (the
//!   inverse warp). Flex has no grid-sample kernel of its own, so Burn
//!   composes it from dozens of gathers, clamps and products whose
//!   backward scatters; this is one pass each way ([`grid_sample`](self::grid_sample)).
//! - [`conv2d`]: the convolution's forward, input gradient and weight
//!   gradient as one matrix product per image over its patch matrix
//!   ([`conv_gemm`]), in place of Flex's tiled forward, its transposed
//!   convolution and Burn's default weight gradient.
//!
//! Each has a reference, the Burn operations it replaces
//! ([`box_mean_reference`], [`grid_sample_reference`], Burn's `conv2d`):
//! they run on every other device (wgpu, cuda) and under
//! [`with_reference_ops`], and the tests hold the kernels to them, values and
//! gradients. The kernels are f32 only, like training.

pub mod box_mean;
pub mod conv_gemm;
pub mod grid_sample;

use std::cell::Cell;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::Autodiff;
use burn::backend::flex::{Flex, FlexTensor};
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Backend, Dispatch, DispatchDevice};
use burn::tensor::module::avg_pool2d;
use burn::tensor::ops::{AvgPoolOptions, ConvOptions, GridSampleOptions, GridSamplePaddingMode, InterpolateMode};
use burn::tensor::{DType, Shape, Tensor, TensorData};

use grid_sample::SampleShape;

/// The training operations with kernels of their own (see the module docs).
#[backend_extension(Flex, Autodiff)]
pub trait TrainKernels: Backend {
    /// `k×k` box mean (`k` odd) of `[B, C, H, W]`, counting only pixels inside the image.
    fn box_mean(x: FloatTensor<Self>, k: usize) -> FloatTensor<Self>;
    /// Bilinear, border-padded, `align_corners = false` sampling of `image`
    /// `[N, C, H_in, W_in]` at `grid` `[N, H_out, W_out, 2]`.
    fn grid_sample_border(image: FloatTensor<Self>, grid: FloatTensor<Self>) -> FloatTensor<Self>;
    /// Square convolution without bias of `x` `[N, C_in, H, W]` by `weight`
    /// `[C_out, C_in, k, k]`, stride `stride`, zero padding `pad` on every side.
    fn conv2d_no_bias(x: FloatTensor<Self>, weight: FloatTensor<Self>, stride: usize, pad: usize) -> FloatTensor<Self>;
}

/// `f` of the f32 values of `t` in row-major order (copied only when `t` is a strided view).
fn with_values<R>(t: &FlexTensor, f: impl FnOnce(&[f32]) -> R) -> R {
    assert_eq!(t.dtype(), DType::F32, "flex_ops kernels are f32 only");
    let c = t.to_contiguous();
    let (off, n) = (c.layout().start_offset(), c.layout().num_elements());
    f(&c.storage::<f32>()[off..off + n])
}

fn flex(data: Vec<f32>, shape: Shape) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, shape))
}

fn dims4(t: &FlexTensor) -> [usize; 4] {
    let s = t.layout().shape();
    assert_eq!(s.num_dims(), 4, "flex_ops kernels take rank-4 tensors");
    [s[0], s[1], s[2], s[3]]
}

fn sample_shape(image: &FlexTensor, grid: &FlexTensor) -> SampleShape {
    let [n, c, h_in, w_in] = dims4(image);
    let [gn, h_out, w_out, two] = dims4(grid);
    assert!(gn == n && two == 2, "grid {:?} does not match image {:?}", grid.layout().shape(), image.layout().shape());
    SampleShape { n, c, h_in, w_in, h_out, w_out }
}

fn box_mean_flex(x: &FlexTensor, k: usize, adjoint: bool) -> FlexTensor {
    let [_, _, h, w] = dims4(x);
    let out = with_values(x, |v| if adjoint { box_mean::box_mean_adjoint(v, h, w, k) } else { box_mean::box_mean(v, h, w, k) });
    flex(out, x.layout().shape().clone())
}

fn grid_sample_flex(image: &FlexTensor, grid: &FlexTensor) -> FlexTensor {
    let s = sample_shape(image, grid);
    let out = with_values(image, |img| with_values(grid, |g| grid_sample::forward(img, g, s)));
    flex(out, Shape::new([s.n, s.c, s.h_out, s.w_out]))
}

fn conv_options(stride: usize, pad: usize) -> ConvOptions<2> {
    ConvOptions::new([stride, stride], [pad, pad], [1, 1], 1)
}

/// The geometry of `x` convolved by `weight` with `stride` and `pad`.
fn conv_shape(x: &FlexTensor, weight: &FlexTensor, stride: usize, pad: usize) -> conv_gemm::ConvShape {
    let ([n, c_in, h, w], [c_out, wc, kh, kw]) = (dims4(x), dims4(weight));
    assert_eq!(wc, c_in, "weight {:?} does not match input {:?}", weight.layout().shape(), x.layout().shape());
    let out = |size: usize, k: usize| (size + 2 * pad).checked_sub(k).map_or(0, |d| d / stride + 1);
    conv_gemm::ConvShape { n, c_in, h, w, c_out, kh, kw, stride, pad, h_out: out(h, kh), w_out: out(w, kw) }
}

fn conv_flex(x: FlexTensor, weight: FlexTensor, stride: usize, pad: usize) -> FlexTensor {
    let s = conv_shape(&x, &weight, stride, pad);
    let y = with_values(&x, |xv| with_values(&weight, |wv| conv_gemm::forward(xv, wv, s)));
    flex(y, Shape::new([s.n, s.c_out, s.h_out, s.w_out]))
}

impl TrainKernels for Flex {
    fn conv2d_no_bias(x: FlexTensor, weight: FlexTensor, stride: usize, pad: usize) -> FlexTensor {
        conv_flex(x, weight, stride, pad)
    }

    fn box_mean(x: FlexTensor, k: usize) -> FlexTensor {
        box_mean_flex(&x, k, false)
    }

    fn grid_sample_border(image: FlexTensor, grid: FlexTensor) -> FlexTensor {
        grid_sample_flex(&image, &grid)
    }
}

#[derive(Debug)]
struct BoxMeanBackward;

impl Backward<Flex, 1> for BoxMeanBackward {
    type State = usize;

    fn backward(self, ops: Ops<usize, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        if let Some(node) = parent {
            grads.register::<Flex>(node.id, box_mean_flex(&grad, ops.state, true));
        }
    }
}

#[derive(Debug)]
struct GridSampleBackward;

impl Backward<Flex, 2> for GridSampleBackward {
    type State = (FlexTensor, FlexTensor);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_image, node_grid] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (image, grid) = ops.state;
        let s = sample_shape(&image, &grid);
        let (gi, gg) = with_values(&image, |img| with_values(&grid, |g| with_values(&grad, |gr| grid_sample::backward(img, g, gr, s))));
        if let Some(node) = node_image {
            grads.register::<Flex>(node.id, flex(gi, image.layout().shape().clone()));
        }
        if let Some(node) = node_grid {
            grads.register::<Flex>(node.id, flex(gg, grid.layout().shape().clone()));
        }
    }
}

#[derive(Debug)]
struct ConvBackward;

impl Backward<Flex, 2> for ConvBackward {
    /// Input, weight, stride, padding.
    type State = (FlexTensor, FlexTensor, usize, usize);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (x, weight, stride, pad) = ops.state;
        let s = conv_shape(&x, &weight, stride, pad);
        assert_eq!(dims4(&grad), [s.n, s.c_out, s.h_out, s.w_out], "output gradient of conv {s:?}");
        if let Some(node) = node_w {
            let dw = with_values(&x, |xv| with_values(&grad, |gv| conv_gemm::weight_grad(xv, gv, s)));
            grads.register::<Flex>(node.id, flex(dw, weight.layout().shape().clone()));
        }
        if let Some(node) = node_x {
            let dx = with_values(&grad, |gv| with_values(&weight, |wv| conv_gemm::input_grad(gv, wv, s)));
            grads.register::<Flex>(node.id, flex(dx, x.layout().shape().clone()));
        }
    }
}

impl<C: CheckpointStrategy> TrainKernels for Autodiff<Flex, C> {
    fn conv2d_no_bias(x: FloatTensor<Self>, weight: FloatTensor<Self>, stride: usize, pad: usize) -> FloatTensor<Self> {
        match ConvBackward.prepare::<C>([x.node(), weight.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = conv_flex(x.primitive().clone(), weight.primitive().clone(), stride, pad);
                prep.finish((x.into_primitive(), weight.into_primitive(), stride, pad), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(conv_flex(x.into_primitive(), weight.into_primitive(), stride, pad)),
        }
    }

    fn box_mean(x: FloatTensor<Self>, k: usize) -> FloatTensor<Self> {
        match BoxMeanBackward.prepare::<C>([x.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(k, box_mean_flex(x.primitive(), k, false)),
            OpsKind::UnTracked(prep) => prep.finish(box_mean_flex(x.primitive(), k, false)),
        }
    }

    fn grid_sample_border(image: FloatTensor<Self>, grid: FloatTensor<Self>) -> FloatTensor<Self> {
        match GridSampleBackward.prepare::<C>([image.node(), grid.node()]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let out = grid_sample_flex(image.primitive(), grid.primitive());
                prep.finish((image.into_primitive(), grid.into_primitive()), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(grid_sample_flex(image.primitive(), grid.primitive())),
        }
    }
}

thread_local! {
    static REFERENCE: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with the reference compositions in place of the kernels on this
/// thread (the equivalence test and `dpvo bench-train --reference-ops`).
pub fn with_reference_ops<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            REFERENCE.with(|r| r.set(self.0));
        }
    }
    let _restore = Restore(REFERENCE.with(|r| r.replace(true)));
    f()
}

/// Whether the kernels run: on Flex, outside [`with_reference_ops`].
fn kernels_for(t: &Tensor<4>) -> bool {
    matches!(t.device().without_autodiff().as_dispatch(), DispatchDevice::Flex(_)) && !REFERENCE.with(Cell::get)
}

/// `k×k` box mean (`k` odd) of `x` `[B, C, H, W]` over the window's pixels
/// inside the image; same shape. The kernel on Flex, [`box_mean_reference`]
/// elsewhere and under [`with_reference_ops`].
pub fn box_mean(x: Tensor<4>, k: usize) -> Tensor<4> {
    if !kernels_for(&x) {
        return box_mean_reference(x, k);
    }
    Tensor::from_dispatch(<Dispatch as TrainKernels>::box_mean(x.into_dispatch(), k))
}

/// [`box_mean`] composed of Burn operations: a `1×k` then a `k×1` `avg_pool2d`
/// without the padding in the count.
pub fn box_mean_reference(x: Tensor<4>, k: usize) -> Tensor<4> {
    let pass = |x: Tensor<4>, kh: usize, kw: usize| {
        let opts = AvgPoolOptions::new([kh, kw]).with_stride([1, 1]).with_padding([kh / 2, kw / 2]).with_count_include_pad(false);
        avg_pool2d(x, opts)
    };
    pass(pass(x, 1, k), k, 1)
}

/// Square convolution of `x` `[N, C_in, H, W]` by `weight` `[C_out, C_in, k,
/// k]` (and `bias` `[C_out]`), stride `stride`, zero padding `pad`: the
/// per-image products of [`conv_gemm`], forward and backward, on Flex;
/// Burn's `conv2d` elsewhere and under [`with_reference_ops`].
pub fn conv2d(x: Tensor<4>, weight: Tensor<4>, bias: Option<Tensor<1>>, stride: usize, pad: usize) -> Tensor<4> {
    if !kernels_for(&x) {
        return burn::tensor::module::conv2d(x, weight, bias, conv_options(stride, pad));
    }
    let [c_out, _, _, _] = weight.dims();
    let y = Tensor::from_dispatch(<Dispatch as TrainKernels>::conv2d_no_bias(x.into_dispatch(), weight.into_dispatch(), stride, pad));
    match bias {
        Some(b) => y + b.reshape([1, c_out, 1, 1]),
        None => y,
    }
}

/// `image` `[N, C, H_in, W_in]` sampled at the normalised `grid` `[N, H_out, W_out, 2]`:
/// bilinear, border padding, `align_corners = false`. The kernel on Flex,
/// [`grid_sample_reference`] elsewhere and under [`with_reference_ops`].
pub fn grid_sample_border(image: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    if !kernels_for(&image) {
        return grid_sample_reference(image, grid);
    }
    Tensor::from_dispatch(<Dispatch as TrainKernels>::grid_sample_border(image.into_dispatch(), grid.into_dispatch()))
}

/// [`grid_sample_border`] through Burn's `grid_sample_2d`.
pub fn grid_sample_reference(image: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    let opts = GridSampleOptions::new(InterpolateMode::Bilinear).with_padding_mode(GridSamplePaddingMode::Border).with_align_corners(false);
    image.grid_sample_2d(grid, opts)
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, Distribution};

    use super::*;

    fn device() -> Device {
        Device::flex().autodiff()
    }

    /// `max |a − b| / max |b|`.
    fn rel_err(a: Tensor<4>, b: Tensor<4>) -> f32 {
        let scale: f32 = b.clone().abs().max().into_scalar();
        let diff: f32 = (a - b).abs().max().into_scalar();
        diff / scale.max(1e-12)
    }

    fn random(shape: [usize; 4], lo: f64, hi: f64) -> Tensor<4> {
        Tensor::<4>::random(shape, Distribution::Uniform(lo, hi), &device())
    }

    /// The kernel and the `avg_pool2d` composition agree to f32 rounding, in
    /// value and in the gradient of a weighted sum.
    #[test]
    fn box_mean_is_the_avg_pool_composition_forward_and_backward() {
        for (shape, k) in [([2, 3, 9, 13], 3), ([1, 2, 6, 5], 5), ([3, 1, 1, 7], 3), ([1, 1, 4, 4], 7)] {
            let x = random(shape, -1.0, 1.0).require_grad();
            let w = random(shape, -1.0, 1.0);
            let y = box_mean(x.clone(), k);
            let y_ref = with_reference_ops(|| box_mean(x.clone(), k));
            assert!(rel_err(y.clone(), y_ref.clone()) < 1e-6, "{shape:?} k{k}: forward");
            let g = x.grad(&(y * w.clone()).sum().backward()).expect("gradient");
            let g_ref = x.grad(&(y_ref * w).sum().backward()).expect("gradient");
            let err = rel_err(g, g_ref);
            assert!(err < 1e-5, "{shape:?} k{k}: gradient {err}");
        }
    }

    /// The kernel and Burn's `grid_sample_2d` agree to f32 rounding, in value
    /// and in both gradients, with grid values past the image's edges (the
    /// border clamp) and inside.
    #[test]
    fn grid_sample_is_burns_grid_sample_forward_and_backward() {
        for (img, hw) in [([2, 3, 5, 7], [4, 6]), ([1, 7, 8, 3], [8, 3]), ([3, 1, 1, 4], [2, 2])] {
            let image = random(img, -1.0, 1.0).require_grad();
            let grid = random([img[0], hw[0], hw[1], 2], -1.3, 1.3).require_grad();
            let w = random([img[0], img[1], hw[0], hw[1]], -1.0, 1.0);
            let y = grid_sample_border(image.clone(), grid.clone());
            let y_ref = grid_sample_reference(image.clone(), grid.clone());
            assert!(rel_err(y.clone(), y_ref.clone()) < 1e-6, "{img:?}: forward");
            let g = (y * w.clone()).sum().backward();
            let g_ref = (y_ref * w).sum().backward();
            for (name, t) in [("image", &image), ("grid", &grid)] {
                let err = rel_err(t.grad(&g).expect("gradient"), t.grad(&g_ref).expect("gradient"));
                assert!(err < 1e-5, "{img:?}: {name} gradient {err}");
            }
        }
    }

    /// The per-image products are Burn's `conv2d` (forward, input, weight and
    /// bias gradients) for strides 1 and 2, kernels 1 to 7 (the 1×1
    /// stride-1 path without a patch matrix too), odd and even sizes and
    /// batches of 1 to 3.
    #[test]
    fn conv2d_is_burns_conv2d_forward_and_backward() {
        for (x_shape, c_out, k, stride) in [
            ([2, 3, 9, 13], 4, 3, 1),
            ([1, 2, 8, 6], 3, 7, 2),
            ([3, 4, 5, 5], 2, 1, 2),
            ([2, 5, 6, 7], 3, 5, 2),
            ([2, 6, 4, 5], 3, 1, 1),
            ([3, 3, 8, 10], 4, 3, 2),
        ] {
            let x = random(x_shape, -1.0, 1.0).require_grad();
            let w = random([c_out, x_shape[1], k, k], -0.5, 0.5).require_grad();
            let b = Tensor::<1>::random([c_out], Distribution::Uniform(-1.0, 1.0), &device()).require_grad();
            let y = conv2d(x.clone(), w.clone(), Some(b.clone()), stride, k / 2);
            let y_ref = with_reference_ops(|| conv2d(x.clone(), w.clone(), Some(b.clone()), stride, k / 2));
            assert!(rel_err(y.clone(), y_ref.clone()) < 1e-6, "{x_shape:?} k{k}/{stride}: forward");
            let r = random(y.dims(), -1.0, 1.0);
            let (g, g_ref) = ((y * r.clone()).sum().backward(), (y_ref * r).sum().backward());
            for (name, a, b) in [
                ("input", x.grad(&g), x.grad(&g_ref)),
                ("weight", w.grad(&g), w.grad(&g_ref)),
                ("bias", b.grad(&g).map(|t| t.reshape([1, 1, 1, c_out])), b.grad(&g_ref).map(|t| t.reshape([1, 1, 1, c_out]))),
            ] {
                let err = rel_err(a.expect("gradient"), b.expect("gradient"));
                assert!(err < 1e-5, "{x_shape:?} k{k}/{stride}: {name} gradient {err}");
            }
        }
    }

    /// Off Flex or under [`with_reference_ops`] the composition runs; the
    /// flag is per thread and restored afterwards.
    #[test]
    fn reference_ops_are_scoped() {
        assert!(kernels_for(&random([1, 1, 2, 2], 0.0, 1.0)));
        with_reference_ops(|| assert!(!kernels_for(&random([1, 1, 2, 2], 0.0, 1.0))));
        assert!(kernels_for(&random([1, 1, 2, 2], 0.0, 1.0)));
    }
}
