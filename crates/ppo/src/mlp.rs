//! The actor's and the critic's network: a multilayer perceptron with tanh hidden layers and
//! a linear output, all its parameters in one flat f32 vector.
//!
//! Forward and backward are written here on `gemm` (candle's own matrix kernel, called
//! single-threaded) and wrapped as a candle [`CustomOp2`], so the PPO loss in `ppo.rs` is
//! differentiated by candle straight through the network. Measured on this machine, candle's
//! generic path spent half an update in glibc's `tanhf`, allocated and zero-filled a gradient
//! tensor per graph node and ran its thread pools on tiny matrices; the fused op does one
//! matrix product and one fused bias+tanh pass per layer, and leaves threading to the caller.
//!
//! Parameter layout, layer by layer: the weight `W` (out x in, row-major, as candle-nn's
//! `Linear` and PyTorch store it) followed by the bias `b` (out). A layer computes
//! `y = x W^T + b`.

use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Storage, Tensor};
use rand::Rng;
use rand_distr::StandardNormal;

/// Shape of an MLP: `sizes = [input, hidden.., output]`, tanh after every hidden layer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MlpShape {
    sizes: Vec<usize>,
    /// Offset of each layer's weight in the flat parameter vector; its bias follows it.
    offsets: Vec<usize>,
    n_params: usize,
}

impl MlpShape {
    /// An MLP from `input` through `hidden` to `output` (all sizes at least 1).
    pub fn new(input: usize, hidden: &[usize], output: usize) -> Self {
        let mut sizes = Vec::with_capacity(hidden.len() + 2);
        sizes.push(input);
        sizes.extend_from_slice(hidden);
        sizes.push(output);
        let mut offsets = Vec::with_capacity(sizes.len() - 1);
        let mut n_params = 0;
        for w in sizes.windows(2) {
            offsets.push(n_params);
            n_params += w[1] * w[0] + w[1];
        }
        MlpShape {
            sizes,
            offsets,
            n_params,
        }
    }

    /// `[input, hidden.., output]`.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Number of layers (weight matrices).
    pub fn layers(&self) -> usize {
        self.sizes.len() - 1
    }

    /// Input width.
    pub fn input(&self) -> usize {
        self.sizes[0]
    }

    /// Output width.
    pub fn output(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// Length of the flat parameter vector.
    pub fn n_params(&self) -> usize {
        self.n_params
    }

    /// `(in, out)` of layer `l`.
    pub(crate) fn layer_dims(&self, l: usize) -> (usize, usize) {
        (self.sizes[l], self.sizes[l + 1])
    }

    /// Range of layer `l`'s weight (out x in) in the flat vector.
    pub(crate) fn weight_range(&self, l: usize) -> std::ops::Range<usize> {
        let (i, o) = self.layer_dims(l);
        self.offsets[l]..self.offsets[l] + o * i
    }

    /// Range of layer `l`'s bias (out) in the flat vector.
    pub(crate) fn bias_range(&self, l: usize) -> std::ops::Range<usize> {
        let (i, o) = self.layer_dims(l);
        let start = self.offsets[l] + o * i;
        start..start + o
    }

    fn max_width(&self) -> usize {
        self.sizes[1..].iter().copied().max().unwrap_or(0)
    }

    /// Orthogonal weights (gain `hidden_gain` on hidden layers, `output_gain` on the last),
    /// zero biases: the usual PPO initialisation.
    pub(crate) fn init(&self, rng: &mut impl Rng, hidden_gain: f64, output_gain: f64) -> Vec<f32> {
        let mut params = vec![0.0f32; self.n_params];
        for l in 0..self.layers() {
            let (i, o) = self.layer_dims(l);
            let gain = if l + 1 == self.layers() {
                output_gain
            } else {
                hidden_gain
            };
            let w = orthogonal(o, i, gain, rng);
            params[self.weight_range(l)]
                .iter_mut()
                .zip(w)
                .for_each(|(p, w)| *p = w as f32);
        }
        params
    }

    /// Forward pass of `n` rows `x` (n x input): writes the output (n x output) to `out` and,
    /// when `hidden` is given, the post-tanh activations of every hidden layer (for backward).
    pub(crate) fn forward(
        &self,
        params: &[f32],
        x: &[f32],
        n: usize,
        mut hidden: Option<&mut Vec<Vec<f32>>>,
        out: &mut Vec<f32>,
    ) {
        assert_eq!(params.len(), self.n_params, "mlp parameter count");
        assert_eq!(x.len(), n * self.input(), "mlp input length");
        let layers = self.layers();
        if let Some(h) = hidden.as_deref_mut() {
            h.resize_with(layers - 1, Vec::new);
        }
        // Without a trace the hidden activations ping-pong between two buffers.
        let mut ping = Vec::new();
        let mut pong = Vec::new();
        for l in 0..layers {
            let (i, o) = self.layer_dims(l);
            let last = l + 1 == layers;
            let mut dst = if last {
                std::mem::take(out)
            } else if let Some(h) = hidden.as_deref_mut() {
                std::mem::take(&mut h[l])
            } else {
                std::mem::take(&mut pong)
            };
            dst.resize(n * o, 0.0);
            {
                let input: &[f32] = if l == 0 {
                    x
                } else if let Some(h) = hidden.as_deref() {
                    &h[l - 1]
                } else {
                    &ping
                };
                // dst = input W^T: W^T's element (k, j) is W[j * i + k].
                matmul(
                    n,
                    o,
                    i,
                    &mut dst,
                    input,
                    (i, 1),
                    &params[self.weight_range(l)],
                    (1, i),
                );
            }
            let b = &params[self.bias_range(l)];
            if last {
                add_bias(&mut dst, b);
                *out = dst;
            } else {
                bias_tanh(&mut dst, b);
                if let Some(h) = hidden.as_deref_mut() {
                    h[l] = dst;
                } else {
                    pong = std::mem::replace(&mut ping, dst);
                }
            }
        }
    }

    /// Backward pass: from `d_out` = dL/d(output) (n x output) and the trace of the forward
    /// pass on the same `x`, writes dL/d(params) to `grad` (overwritten, length n_params).
    pub(crate) fn backward(
        &self,
        params: &[f32],
        x: &[f32],
        n: usize,
        hidden: &[Vec<f32>],
        d_out: &[f32],
        grad: &mut [f32],
    ) {
        assert_eq!(params.len(), self.n_params, "mlp parameter count");
        assert_eq!(grad.len(), self.n_params, "mlp gradient length");
        assert_eq!(d_out.len(), n * self.output(), "mlp output-gradient length");
        assert_eq!(hidden.len(), self.layers() - 1, "mlp trace depth");
        let width = self.max_width();
        // dz: dL/d(pre-activation) of the current layer; da: dL/d(its input).
        let mut dz = Vec::with_capacity(n * width);
        dz.extend_from_slice(d_out);
        let mut da = Vec::with_capacity(n * width);
        for l in (0..self.layers()).rev() {
            let (i, o) = self.layer_dims(l);
            let input: &[f32] = if l == 0 { x } else { &hidden[l - 1] };
            // dW = dz^T input (o x i): dz^T's element (r, k) is dz[k * o + r].
            let (w_grad, b_grad) = grad[self.offsets[l]..].split_at_mut(o * i);
            matmul(o, i, n, w_grad, &dz, (1, o), input, (i, 1));
            column_sums(&dz, o, &mut b_grad[..o]);
            if l > 0 {
                // da = dz W (n x i), then through tanh: dz' = da (1 - h^2).
                da.resize(n * i, 0.0);
                matmul(
                    n,
                    i,
                    o,
                    &mut da,
                    &dz,
                    (o, 1),
                    &params[self.weight_range(l)],
                    (i, 1),
                );
                tanh_backward(&mut da, &hidden[l - 1]);
                std::mem::swap(&mut dz, &mut da);
            }
        }
    }
}

/// `dst (m x n, row-major) = lhs (m x k) rhs (k x n)`, operands given by (row, column) strides.
/// Single-threaded: threads are spent one level up, on independent chunks of the batch.
#[allow(clippy::too_many_arguments)]
fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
) {
    assert!(dst.len() >= m * n, "matmul destination too short");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        dst[..m * n].fill(0.0);
        return;
    }
    // The furthest element each operand is read at: keeps the unsafe call in bounds.
    assert!(
        (m - 1) * lhs_rs + (k - 1) * lhs_cs < lhs.len(),
        "matmul lhs too short"
    );
    assert!(
        (k - 1) * rhs_rs + (n - 1) * rhs_cs < rhs.len(),
        "matmul rhs too short"
    );
    // SAFETY: every index gemm touches is within the slices, as asserted above; dst is
    // exclusively borrowed and does not alias lhs or rhs.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

fn add_bias(rows: &mut [f32], b: &[f32]) {
    for row in rows.chunks_exact_mut(b.len()) {
        row.iter_mut().zip(b).for_each(|(y, b)| *y += b);
    }
}

fn column_sums(rows: &[f32], width: usize, out: &mut [f32]) {
    out.fill(0.0);
    for row in rows.chunks_exact(width) {
        out.iter_mut().zip(row).for_each(|(s, v)| *s += v);
    }
}

fn tanh_backward(da: &mut [f32], h: &[f32]) {
    da.iter_mut().zip(h).for_each(|(d, h)| *d *= 1.0 - h * h);
}

/// In place `y = tanh(y + b)` row by row.
fn bias_tanh(rows: &mut [f32], b: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return unsafe { bias_tanh_avx512(rows, b) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { bias_tanh_avx2(rows, b) };
        }
    }
    bias_tanh_generic(rows, b)
}

// The same code compiled for wider vectors; no FMA contraction (Rust never fuses a*b+c on its
// own), so every path gives bit-identical results.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn bias_tanh_avx512(rows: &mut [f32], b: &[f32]) {
    bias_tanh_generic(rows, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bias_tanh_avx2(rows: &mut [f32], b: &[f32]) {
    bias_tanh_generic(rows, b)
}

#[inline(always)]
fn bias_tanh_generic(rows: &mut [f32], b: &[f32]) {
    for row in rows.chunks_exact_mut(b.len()) {
        row.iter_mut()
            .zip(b)
            .for_each(|(y, b)| *y = fast_tanh(*y + b));
    }
}

/// tanh by a 13/6 rational approximation (the one Eigen uses for float), branch-free so that
/// it vectorises. Maximum absolute error against f64 tanh: below 5e-7 (about 7 ulp near +-1) over all of f32
/// (tested); NaN stays NaN.
#[inline(always)]
pub fn fast_tanh(x: f32) -> f32 {
    // Beyond +-7.9 the rational form drifts past 1 while tanh rounds to +-1.
    const CLAMP: f32 = 7.905_311;
    const A1: f32 = 4.893_524_6e-3;
    const A3: f32 = 6.372_619_3e-4;
    const A5: f32 = 1.485_722_4e-5;
    const A7: f32 = 5.122_297e-8;
    const A9: f32 = -8.604_672e-11;
    const A11: f32 = 2.000_188e-13;
    const A13: f32 = -2.760_768_5e-16;
    const B0: f32 = 4.893_525e-3;
    const B2: f32 = 2.268_434_6e-3;
    const B4: f32 = 1.185_347_1e-4;
    const B6: f32 = 1.198_258_4e-6;
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let p = ((((((A13 * x2 + A11) * x2 + A9) * x2 + A7) * x2 + A5) * x2 + A3) * x2 + A1) * x;
    let q = ((B6 * x2 + B4) * x2 + B2) * x2 + B0;
    p / q
}

/// `rows x cols` matrix with orthonormal rows or columns (whichever are fewer), times `gain`.
fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut impl Rng) -> Vec<f64> {
    // Orthonormalise the shorter side's vectors, each of the longer side's length.
    let (count, len) = if rows <= cols {
        (rows, cols)
    } else {
        (cols, rows)
    };
    let mut v: Vec<Vec<f64>> = (0..count)
        .map(|_| (0..len).map(|_| rng.sample(StandardNormal)).collect())
        .collect();
    // Modified Gram-Schmidt, twice for numerical orthogonality.
    for j in 0..count {
        for _ in 0..2 {
            for i in 0..j {
                let d: f64 = v[i].iter().zip(&v[j]).map(|(a, b)| a * b).sum();
                let (head, tail) = v.split_at_mut(j);
                tail[0]
                    .iter_mut()
                    .zip(&head[i])
                    .for_each(|(b, a)| *b -= d * a);
            }
        }
        let norm = v[j].iter().map(|a| a * a).sum::<f64>().sqrt().max(1e-12);
        v[j].iter_mut().for_each(|a| *a /= norm);
    }
    let mut out = vec![0.0; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            out[r * cols + c] = gain * if rows <= cols { v[r][c] } else { v[c][r] };
        }
    }
    out
}

/// The MLP as a candle op of two arguments: the input rows (n x input) and the flat
/// parameter vector. Its backward gives the gradient of the parameters only (the input is
/// data), so candle's `backward()` reaches the network's weights through it.
pub(crate) struct MlpOp {
    shape: MlpShape,
    /// Post-tanh activations from the forward pass, kept for the backward pass.
    trace: Mutex<Vec<Vec<f32>>>,
}

impl MlpOp {
    pub(crate) fn new(shape: &MlpShape) -> Self {
        MlpOp {
            shape: shape.clone(),
            trace: Mutex::new(Vec::new()),
        }
    }
}

fn contiguous_f32<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    let (start, end) = l
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg(format!("mlp: {what} is not contiguous")))?;
    Ok(&s.as_slice::<f32>()?[start..end])
}

fn storage_f32<'a>(s: &'a Storage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    match s {
        Storage::Cpu(s) => contiguous_f32(s, l, what),
        _ => Err(candle_core::Error::Msg(format!(
            "mlp: {what} is not on the cpu"
        ))),
    }
}

impl CustomOp2 for MlpOp {
    fn name(&self) -> &'static str {
        "astrodog-mlp"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(s1, l1, "input")?;
        let params = contiguous_f32(s2, l2, "parameters")?;
        let (n, width) = l1.shape().dims2()?;
        if width != self.shape.input() || params.len() != self.shape.n_params() {
            return Err(candle_core::Error::Msg(format!(
                "mlp: input width {width} / {} parameters do not fit {:?}",
                params.len(),
                self.shape.sizes()
            )));
        }
        let mut trace = self
            .trace
            .lock()
            .map_err(|_| candle_core::Error::Msg("mlp: poisoned".into()))?;
        let mut out = Vec::new();
        self.shape.forward(params, x, n, Some(&mut trace), &mut out);
        Ok((CpuStorage::F32(out), Shape::from((n, self.shape.output()))))
    }

    fn bwd(
        &self,
        arg1: &Tensor,
        arg2: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let n = arg1.dim(0)?;
        let d_out = grad_res.contiguous()?;
        let trace = self
            .trace
            .lock()
            .map_err(|_| candle_core::Error::Msg("mlp: poisoned".into()))?;
        let mut grad = vec![0.0f32; self.shape.n_params()];
        {
            let (s1, l1) = arg1.storage_and_layout();
            let (s2, l2) = arg2.storage_and_layout();
            let (s3, l3) = d_out.storage_and_layout();
            let x = storage_f32(&s1, l1, "input")?;
            let params = storage_f32(&s2, l2, "parameters")?;
            let d = storage_f32(&s3, l3, "output gradient")?;
            if x.len() != n * self.shape.input() || d.len() != n * self.shape.output() {
                return Err(candle_core::Error::Msg("mlp: backward shapes".into()));
            }
            self.shape.backward(params, x, n, &trace, d, &mut grad);
        }
        let grad = Tensor::from_vec(grad, self.shape.n_params(), arg2.device())?;
        Ok((None, Some(grad)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The stated bound of `fast_tanh`'s error.
    const TANH_MAX_ABS_ERROR: f64 = 5e-7;

    #[test]
    fn fast_tanh_is_accurate_to_the_stated_bound() {
        let mut worst = (0.0f64, 0.0f32);
        let mut check = |x: f32| {
            let y = fast_tanh(x);
            assert!(y.abs() <= 1.0, "tanh({x}) = {y} outside [-1, 1]");
            let err = (y as f64 - (x as f64).tanh()).abs();
            if err > worst.0 {
                worst = (err, x);
            }
        };
        // Dense over the range where tanh is not yet +-1, then far out.
        let steps = 4_000_000;
        for i in 0..=steps {
            check(-10.0 + 20.0 * i as f32 / steps as f32);
        }
        for x in [
            0.0,
            -0.0,
            1e-30,
            -1e-30,
            1e-7,
            20.0,
            -20.0,
            1e10,
            -1e10,
            f32::MAX,
            f32::MIN,
        ] {
            check(x);
        }
        assert!(
            worst.0 < TANH_MAX_ABS_ERROR,
            "max error {:e} at {}",
            worst.0,
            worst.1
        );
        assert!(fast_tanh(f32::NAN).is_nan());
        assert_eq!(fast_tanh(0.0), 0.0);
        assert_eq!(fast_tanh(-0.7), -fast_tanh(0.7), "odd symmetry");
    }

    #[test]
    fn vectorised_bias_tanh_equals_the_scalar_code_bit_for_bit() {
        let b: Vec<f32> = (0..13).map(|i| i as f32 * 0.37 - 2.0).collect();
        let rows: Vec<f32> = (0..13 * 29)
            .map(|i| (i as f32 * 0.731).sin() * 6.0)
            .collect();
        let mut fast = rows.clone();
        bias_tanh(&mut fast, &b);
        let mut slow = rows.clone();
        for row in slow.chunks_exact_mut(13) {
            row.iter_mut()
                .zip(&b)
                .for_each(|(y, b)| *y = fast_tanh(*y + b));
        }
        assert_eq!(
            fast.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            slow.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }

    /// The same network in f64 with the exact tanh: the reference for forward and backward.
    fn forward_f64(shape: &MlpShape, params: &[f64], x: &[f64], n: usize) -> Vec<f64> {
        let mut a = x.to_vec();
        for l in 0..shape.layers() {
            let (i, o) = shape.layer_dims(l);
            let w = &params[shape.weight_range(l)];
            let b = &params[shape.bias_range(l)];
            let mut y = vec![0.0; n * o];
            for r in 0..n {
                for j in 0..o {
                    let mut s = b[j];
                    for k in 0..i {
                        s += a[r * i + k] * w[j * i + k];
                    }
                    y[r * o + j] = if l + 1 == shape.layers() { s } else { s.tanh() };
                }
            }
            a = y;
        }
        a
    }

    #[test]
    fn forward_and_backward_match_an_f64_reference() {
        let shape = MlpShape::new(5, &[7, 6], 3);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let params: Vec<f32> = (0..shape.n_params())
            .map(|_| rng.random_range(-0.8..0.8))
            .collect();
        let n = 9;
        let x: Vec<f32> = (0..n * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
        let weights: Vec<f32> = (0..n * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let p64: Vec<f64> = params.iter().map(|&p| p as f64).collect();
        let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();

        let mut trace = Vec::new();
        let mut out = Vec::new();
        shape.forward(&params, &x, n, Some(&mut trace), &mut out);
        let reference = forward_f64(&shape, &p64, &x64, n);
        for (a, b) in out.iter().zip(&reference) {
            assert!((*a as f64 - b).abs() < 1e-5, "forward {a} vs {b}");
        }
        let mut plain = Vec::new();
        shape.forward(&params, &x, n, None, &mut plain);
        assert_eq!(out, plain, "with and without a trace");

        // L = sum(weights * out): dL/d(out) = weights.
        let mut grad = vec![0.0f32; shape.n_params()];
        shape.backward(&params, &x, n, &trace, &weights, &mut grad);
        let loss = |p: &[f64]| -> f64 {
            forward_f64(&shape, p, &x64, n)
                .iter()
                .zip(&weights)
                .map(|(o, w)| o * *w as f64)
                .sum()
        };
        let h = 1e-6;
        for k in 0..shape.n_params() {
            let mut p = p64.clone();
            p[k] += h;
            let up = loss(&p);
            p[k] -= 2.0 * h;
            let down = loss(&p);
            let numeric = (up - down) / (2.0 * h);
            assert!(
                (grad[k] as f64 - numeric).abs() < 1e-4 * (1.0 + numeric.abs()),
                "parameter {k}: backward {} vs numeric {numeric}",
                grad[k]
            );
        }
    }

    #[test]
    fn orthogonal_init_has_orthonormal_rows_or_columns() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for (rows, cols) in [(4, 9), (9, 4), (6, 6)] {
            let w = orthogonal(rows, cols, 2.0, &mut rng);
            let (count, len) = (rows.min(cols), rows.max(cols));
            // Element k of vector v: a row when rows are the shorter side, else a column.
            let at = |v: usize, k: usize| {
                if rows <= cols {
                    w[v * cols + k]
                } else {
                    w[k * cols + v]
                }
            };
            for a in 0..count {
                for b in 0..count {
                    let d: f64 = (0..len).map(|k| at(a, k) * at(b, k)).sum();
                    let want = if a == b { 4.0 } else { 0.0 };
                    assert!((d - want).abs() < 1e-9, "{rows}x{cols}: <{a},{b}> = {d}");
                }
            }
        }
    }
}
