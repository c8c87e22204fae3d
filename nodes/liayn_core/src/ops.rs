//! Fused CPU kernels exposed as candle custom ops (forward and backward).
//!
//! One op, [`dense`], is a whole hidden layer of the actor, the critics and the forward model:
//!
//! ```text
//! h   = x W_e^T + b_e                                   (E stacked members, e = 0..E)
//! z   = gamma_e * (h - mean_j h) / sqrt(var_j h + eps) + beta_e      (if layer_norm)
//! y   = act(z)                        act in {identity, ReLU, LeakyReLU(slope)}
//! ```
//!
//! Shapes: `x` is `[B, in]` (shared by all members) or `[E, B, in]`; `W` is `[E, out, in]`;
//! the affine parameters `p` are `[E, 3, out]` (rows bias, gamma, beta) with LayerNorm and
//! `[E, 1, out]` (bias) without; `y` is `[E, B, out]`.
//!
//! Backward, with `dz = dy * act'(y)` and `xhat = (h - mean) * rstd` cached by the forward:
//!
//! ```text
//! dgamma = sum_b dz * xhat          dbeta = sum_b dz
//! dh     = rstd * (g - mean_j g - xhat * mean_j (g * xhat)),   g = dz * gamma
//! dbias  = sum_b dh                 dW_e = dh_e^T x_e           dx = sum_e dh_e W_e
//! ```
//!
//! Why a custom op: candle's `LayerNorm` has no backward (gradients silently stop), and its
//! generic backward computes both matmul gradients even where one side is a constant (the
//! critic's weights in the actor step). Here each gradient is computed only for an argument
//! that tracks gradients (`Tensor::track_op`).
//!
//! On a device other than the CPU the same function is built from differentiable candle
//! primitives ([`dense_reference`]); the tests check that both paths agree, values and
//! gradients, and check the backward against finite differences in f64.
//!
//! Threads ([`set_num_threads`], default 1). With 2, the calling thread and the helper
//! thread of [`crate::pool`] share each layer: a stacked layer's members (the twin critics)
//! one each, a single-member layer's rows in two blocks, a large product's rows in two
//! halves. Each output element is computed the same way whichever thread computes it, and
//! the blocks' bias and LayerNorm gradients are summed in a fixed order, so 1 and 2 threads
//! give the same bits (tested). With more than 2, members go to rayon and gemm threads
//! itself (rayon's futex wake-ups cost more than they save at these sizes on 2 cores).
//!
//! The tape-free passes ([`member_forward`], [`member_backward`]) run one member of an MLP
//! forward and backward on plain slices with the same kernels, without candle's graph: the
//! critic and actor steps use them ([`crate::critic::critic_gradients`],
//! [`crate::actor::policy_gradients`]), so that no gradient is zero-filled and summed into
//! by candle's backward and each thread gets one whole critic (or half of the batch).

use std::mem::MaybeUninit;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use candle_core::{
    bail, CpuStorage, CustomOp3, DType, Device, InplaceOp2, Layout, Shape, Storage, Tensor,
    WithDType,
};
use serde::{Deserialize, Serialize};

use crate::Result;

type CResult<T> = candle_core::Result<T>;

static NUM_THREADS: AtomicUsize = AtomicUsize::new(1);

thread_local! {
    /// [`with_num_threads`]' override for this thread; 0: none.
    static THREADS_HERE: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Sets the number of threads of the fused kernels, process-wide (1 = no threading; 2 = the
/// calling thread and the helper thread of [`crate::pool`]; more = rayon).
pub fn set_num_threads(n: usize) {
    NUM_THREADS.store(n.max(1), Ordering::Relaxed);
}

/// The number of threads of the fused kernels on this thread.
pub fn num_threads() -> usize {
    match THREADS_HERE.with(|c| c.get()) {
        0 => NUM_THREADS.load(Ordering::Relaxed),
        n => n,
    }
}

/// Runs `f` with `n` kernel threads for the calling thread only (tests and benchmarks that
/// compare thread counts side by side, unaffected by [`set_num_threads`] elsewhere).
pub fn with_num_threads<R>(n: usize, f: impl FnOnce() -> R) -> R {
    let was = THREADS_HERE.with(|c| c.replace(n.max(1)));
    let r = f();
    THREADS_HERE.with(|c| c.set(was));
    r
}

/// Element-wise non-linearity after a layer.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Activation {
    /// `y = z` (output layers).
    Identity,
    /// `y = max(0, z)`.
    Relu,
    /// `y = z` if `z > 0`, else `slope * z` (the discriminator uses slope 0.1).
    LeakyRelu(f64),
}

impl Activation {
    /// Applies the activation with differentiable candle primitives.
    pub fn apply(self, z: &Tensor) -> Result<Tensor> {
        Ok(match self {
            Activation::Identity => z.clone(),
            Activation::Relu => z.relu()?,
            Activation::LeakyRelu(slope) => z.maximum(&(z * slope)?)?,
        })
    }

    /// The derivative `act'(z)` as a constant tensor (no graph): 1 where `z > 0`, else
    /// 0 (ReLU) or the slope (LeakyReLU). Exact almost everywhere, since the activations
    /// are piecewise linear.
    pub fn derivative(self, z: &Tensor) -> Result<Tensor> {
        let z = z.detach();
        Ok(match self {
            Activation::Identity => z.ones_like()?,
            Activation::Relu => z.gt(0.0)?.to_dtype(z.dtype())?,
            Activation::LeakyRelu(slope) => {
                let pos = z.gt(0.0)?.to_dtype(z.dtype())?;
                // pos + slope * (1 - pos)
                ((&pos * (1.0 - slope))? + slope)?
            }
        })
    }
}

/// The float types the kernels run on.
pub(crate) trait Real: WithDType {
    fn sqrt(self) -> Self;
    fn tanh(self) -> Self;
}
impl Real for f32 {
    #[inline]
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    #[inline]
    fn tanh(self) -> Self {
        f32::tanh(self)
    }
}
impl Real for f64 {
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline]
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
}

/// Independent accumulators of the reductions below, so that they vectorise.
const LANES: usize = 16;

/// `sum_i v_i`.
#[inline(always)]
fn lane_sum<T: Real>(v: &[T]) -> T {
    let mut acc = [T::zero(); LANES];
    let chunks = v.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..LANES {
            acc[i] += c[i];
        }
    }
    let mut s = T::zero();
    for &r in rest {
        s += r;
    }
    for a in acc {
        s += a;
    }
    s
}

/// `sum_i (v_i - mean)^2`.
#[inline(always)]
fn lane_sum_sq_dev<T: Real>(v: &[T], mean: T) -> T {
    let mut acc = [T::zero(); LANES];
    let chunks = v.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..LANES {
            let d = c[i] - mean;
            acc[i] += d * d;
        }
    }
    let mut s = T::zero();
    for &r in rest {
        s += (r - mean) * (r - mean);
    }
    for a in acc {
        s += a;
    }
    s
}

/// `sum_i a_i b_i`.
#[inline(always)]
fn lane_dot<T: Real>(a: &[T], b: &[T]) -> T {
    let mut acc = [T::zero(); LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..LANES {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s = T::zero();
    for (&x, &y) in ra.iter().zip(rb) {
        s += x * y;
    }
    for v in acc {
        s += v;
    }
    s
}

impl Activation {
    /// `v <- act(v)`, one branch-free loop per activation.
    #[inline(always)]
    fn apply_slice<T: Real>(self, v: &mut [T]) {
        match self {
            Activation::Identity => {}
            Activation::Relu => {
                for x in v {
                    *x = if *x > T::zero() { *x } else { T::zero() };
                }
            }
            Activation::LeakyRelu(s) => {
                let s = T::from_f64(s);
                for x in v {
                    *x = if *x > T::zero() { *x } else { *x * s };
                }
            }
        }
    }

    /// `dz <- dy * act'(z)` (see [`Activation::grad_slice`]) into uninitialised memory, every
    /// element written.
    #[inline(always)]
    fn grad_slice_uninit<T: Real>(self, y: &[T], dy: &[T], dz: &mut [MaybeUninit<T>]) {
        match self {
            Activation::Identity => {
                for (d, &g) in dz.iter_mut().zip(dy) {
                    d.write(g);
                }
            }
            Activation::Relu => {
                for ((d, &yv), &g) in dz.iter_mut().zip(y).zip(dy) {
                    d.write(if yv > T::zero() { g } else { T::zero() });
                }
            }
            Activation::LeakyRelu(s) => {
                let s = T::from_f64(s);
                for ((d, &yv), &g) in dz.iter_mut().zip(y).zip(dy) {
                    d.write(if yv > T::zero() { g } else { g * s });
                }
            }
        }
    }

    /// `dz <- dy * act'(z)`, the derivative read from the output `y` (same sign as `z`).
    #[inline(always)]
    fn grad_slice<T: Real>(self, y: &[T], dy: &[T], dz: &mut [T]) {
        // SAFETY: an initialised slice seen as MaybeUninit, and only initialised values are
        // written into it.
        let dz = unsafe { &mut *(dz as *mut [T] as *mut [MaybeUninit<T>]) };
        self.grad_slice_uninit(y, dy, dz)
    }
}

/// A row-major or strided matrix operand for [`matmul`].
#[derive(Clone, Copy)]
pub(crate) struct Mat<'a, T> {
    pub data: &'a [T],
    /// Stride between rows.
    pub rs: usize,
    /// Stride between columns.
    pub cs: usize,
}

impl<'a, T> Mat<'a, T> {
    /// A row-major `rows x cols` matrix.
    pub fn rows(data: &'a [T], cols: usize) -> Self {
        Mat {
            data,
            rs: cols,
            cs: 1,
        }
    }
    /// The transpose of a row-major matrix with `cols` columns.
    pub fn transposed(data: &'a [T], cols: usize) -> Self {
        Mat {
            data,
            rs: 1,
            cs: cols,
        }
    }
}

/// `dst (m x n, row-major) = lhs (m x k) * rhs (k x n)` into uninitialised memory; returns
/// the now initialised `m * n` prefix of `dst`. gemm with `read_dst = false` stores every
/// element without reading any (and writes zeros when `k = 0`), so no zero-fill is needed.
///
/// With two threads ([`set_num_threads`]) outside a member task, a product of at least
/// [`SPLIT_FLOPS`] is cut into two halves of rows, the second computed by the helper thread
/// ([`crate::pool`]): each element is the same dot product either way, so the result does
/// not depend on the split.
pub(crate) fn matmul_uninit<'a, T: Real>(
    m: usize,
    n: usize,
    k: usize,
    dst: &'a mut [MaybeUninit<T>],
    lhs: Mat<'_, T>,
    rhs: Mat<'_, T>,
) -> &'a mut [T] {
    assert!(dst.len() >= m * n, "matmul: dst too small");
    let dst = &mut dst[..m * n];
    if m >= 16 && 2 * m * n * k >= SPLIT_FLOPS && split_rows() {
        let m1 = m / 2;
        let (top, bottom) = dst.split_at_mut(m1 * n);
        let lhs_bottom = Mat {
            data: &lhs.data[m1 * lhs.rs..],
            ..lhs
        };
        crate::pool::join(
            || {
                matmul_rows(m1, n, k, top, lhs, rhs);
            },
            || {
                matmul_rows(m - m1, n, k, bottom, lhs_bottom, rhs);
            },
        );
        // SAFETY: both halves were written whole by matmul_rows.
        return unsafe { &mut *(dst as *mut [MaybeUninit<T>] as *mut [T]) };
    }
    matmul_rows(m, n, k, dst, lhs, rhs)
}

/// Whether a single-member layer of these sizes is cut into two blocks of rows: a batch of
/// at least 32 and a product of at least [`SPLIT_FLOPS`]. It depends on the shapes only,
/// never on the threads, because the backward sums the blocks' bias and LayerNorm
/// gradients in this order whether or not the helper took a block.
fn row_blocks(batch: usize, inp: usize, out: usize) -> bool {
    batch >= 32 && 2 * batch * inp * out >= SPLIT_FLOPS
}

/// Runs two independent halves of one step (two blocks of a layer's rows, two critics, two
/// halves of a batch): on the caller and the helper thread when [`split_rows`] allows, else
/// one after the other. Either way gemm stays on one thread inside each.
pub(crate) fn run_pair(a: impl FnOnce(), b: impl FnOnce() + Send) {
    let in_task = |f: &mut dyn FnMut()| {
        let was = IN_MEMBER_TASK.with(|c| c.replace(true));
        f();
        IN_MEMBER_TASK.with(|c| c.set(was));
    };
    if split_rows() {
        let (mut a, mut b) = (Some(a), Some(b));
        crate::pool::join(
            || in_task(&mut || (a.take().unwrap())()),
            || in_task(&mut || (b.take().unwrap())()),
        );
    } else {
        a();
        b();
    }
}

/// The smallest product (in FLOPs, ~10 us of gemm) that is split over two threads. The
/// iteration bench was fastest at this threshold among 0.2, 1, 2, 4 and 16 MFLOP: the small
/// first layers (11-14 inputs) are worth splitting for their LayerNorm work.
const SPLIT_FLOPS: usize = 1_000_000;

/// Whether a matmul here may take the helper thread: two threads allowed, and not already
/// inside a member task (which has one thread to itself).
fn split_rows() -> bool {
    num_threads() == 2 && !IN_MEMBER_TASK.with(|c| c.get())
}

/// [`matmul_uninit`] on the calling thread (gemm threads as [`gemm_parallelism`]).
fn matmul_rows<'a, T: Real>(
    m: usize,
    n: usize,
    k: usize,
    dst: &'a mut [MaybeUninit<T>],
    lhs: Mat<'_, T>,
    rhs: Mat<'_, T>,
) -> &'a mut [T] {
    if k == 0 || m == 0 || n == 0 {
        for d in dst.iter_mut() {
            d.write(T::zero());
        }
    } else {
        assert!(
            (m - 1) * lhs.rs + (k - 1) * lhs.cs < lhs.data.len(),
            "matmul: lhs too small"
        );
        assert!(
            (k - 1) * rhs.rs + (n - 1) * rhs.cs < rhs.data.len(),
            "matmul: rhs too small"
        );
        // SAFETY: bounds checked above; gemm only writes dst (read_dst = false).
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                dst.as_mut_ptr() as *mut T,
                1,
                n as isize,
                false,
                lhs.data.as_ptr(),
                lhs.cs as isize,
                lhs.rs as isize,
                rhs.data.as_ptr(),
                rhs.cs as isize,
                rhs.rs as isize,
                T::zero(),
                T::one(),
                false,
                false,
                false,
                gemm_parallelism(),
            )
        }
    }
    // SAFETY: every element of dst was written just above.
    unsafe { &mut *(dst as *mut [MaybeUninit<T>] as *mut [T]) }
}

/// The spare capacity of `v` (of `n` elements) cut in blocks of `block`.
fn uninit_blocks<T>(
    v: &mut Vec<T>,
    n: usize,
    block: usize,
) -> std::slice::ChunksMut<'_, MaybeUninit<T>> {
    v.reserve_exact(n.saturating_sub(v.len()));
    v.spare_capacity_mut()[..n].chunks_mut(block.max(1))
}

/// `(dx, dW, dp)` of one fused layer, each present only where asked for.
type Grads3<T> = (Option<Vec<T>>, Option<Vec<T>>, Option<Vec<T>>);
/// One member's forward outputs: index, `y`, `xhat` and `rstd` blocks.
type FwdTask<'a, T> = (
    usize,
    &'a mut [MaybeUninit<T>],
    Option<&'a mut [MaybeUninit<T>]>,
    Option<&'a mut [MaybeUninit<T>]>,
);
/// One member's backward outputs: index, `dh`, `dp`, `dW` and `dx` blocks.
type BwdTask<'a, T> = (
    usize,
    &'a mut [MaybeUninit<T>],
    Option<&'a mut [T]>,
    Option<&'a mut [MaybeUninit<T>]>,
    Option<&'a mut [MaybeUninit<T>]>,
);

/// gemm's threads: one inside a member task, else [`num_threads`].
fn gemm_parallelism() -> gemm::Parallelism {
    let threads = if IN_MEMBER_TASK.with(|c| c.get()) {
        1
    } else {
        num_threads()
    };
    // Two threads are spent on the members (above); a single-member layer's gemm on two
    // threads through rayon was measured slower than one.
    if threads > 2 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    }
}

/// The contiguous CPU slice behind a tensor's storage and layout.
pub(crate) fn cpu_slice<'a, T: WithDType>(
    storage: &'a Storage,
    layout: &Layout,
) -> CResult<&'a [T]> {
    let Storage::Cpu(cpu) = storage else {
        bail!("liayn: expected a CPU tensor")
    };
    cpu_storage_slice(cpu, layout)
}

fn cpu_storage_slice<'a, T: WithDType>(cpu: &'a CpuStorage, layout: &Layout) -> CResult<&'a [T]> {
    let Some((start, end)) = layout.contiguous_offsets() else {
        bail!("liayn: expected a contiguous tensor")
    };
    Ok(&T::cpu_storage_as_slice(cpu)?[start..end])
}

/// Sizes of one [`dense`] call.
#[derive(Clone, Copy, Debug)]
struct DenseDims {
    members: usize,
    batch: usize,
    inp: usize,
    out: usize,
    /// `x` is `[B, in]`, read by every member.
    shared_x: bool,
    /// Rows of `p`: 3 with LayerNorm (bias, gamma, beta), 1 without (bias).
    p_rows: usize,
}

/// Checks the shapes of a [`dense`] call and returns its sizes.
fn dense_dims(x: &Shape, w: &Shape, p: &Shape, layer_norm: bool) -> CResult<DenseDims> {
    let (members, out, inp) = w.dims3()?;
    let (shared_x, batch) = match *x.dims() {
        [b, i] if i == inp => (true, b),
        [e, b, i] if i == inp && e == members => (false, b),
        _ => bail!("dense: x {x:?} does not match W {w:?}"),
    };
    let p_rows = if layer_norm { 3 } else { 1 };
    if p.dims() != [members, p_rows, out] {
        bail!("dense: p {p:?} should be [{members}, {p_rows}, {out}]");
    }
    Ok(DenseDims {
        members,
        batch,
        inp,
        out,
        shared_x,
        p_rows,
    })
}

/// What the forward keeps for the backward: `xhat` `[E, B, out]` and `rstd` `[E, B]`.
enum LnCache {
    F32(Vec<f32>, Vec<f32>),
    F64(Vec<f64>, Vec<f64>),
}

trait CacheVec: Sized {
    fn wrap(xhat: Vec<Self>, rstd: Vec<Self>) -> LnCache;
    fn unwrap(c: &LnCache) -> Option<(&[Self], &[Self])>;
}
impl CacheVec for f32 {
    fn wrap(xhat: Vec<Self>, rstd: Vec<Self>) -> LnCache {
        LnCache::F32(xhat, rstd)
    }
    fn unwrap(c: &LnCache) -> Option<(&[Self], &[Self])> {
        match c {
            LnCache::F32(a, b) => Some((a, b)),
            LnCache::F64(..) => None,
        }
    }
}
impl CacheVec for f64 {
    fn wrap(xhat: Vec<Self>, rstd: Vec<Self>) -> LnCache {
        LnCache::F64(xhat, rstd)
    }
    fn unwrap(c: &LnCache) -> Option<(&[Self], &[Self])> {
        match c {
            LnCache::F64(a, b) => Some((a, b)),
            LnCache::F32(..) => None,
        }
    }
}

/// The fused layer (see the module docs). One instance per forward call: it holds the
/// LayerNorm statistics of that call for its backward.
struct DenseOp {
    act: Activation,
    layer_norm: bool,
    eps: f64,
    /// Some argument tracks gradients: keep what the backward needs.
    keep_cache: bool,
    cache: Mutex<Option<LnCache>>,
}

/// LayerNorm's epsilon, PyTorch's default.
pub const LAYER_NORM_EPS: f64 = 1e-5;

impl DenseOp {
    /// The forward; keeps the LayerNorm statistics for the backward when `self.keep_cache`.
    /// Members (or a single member's two blocks of rows) run in parallel when two threads
    /// are allowed ([`set_num_threads`]).
    #[inline(always)]
    fn fwd_generic<T: Real + CacheVec>(&self, d: DenseDims, x: &[T], w: &[T], p: &[T]) -> Vec<T> {
        let DenseDims {
            members,
            batch,
            inp,
            out,
            p_rows,
            ..
        } = d;
        let n_out = members * batch * out;
        let mut y: Vec<T> = Vec::with_capacity(n_out);
        let keep = self.layer_norm && self.keep_cache;
        // Written whole by the members (each row's xhat and rstd): no zero-fill.
        let (n_xhat, n_rstd) = if keep {
            (members * batch * out, members * batch)
        } else {
            (0, 0)
        };
        let mut xhat: Vec<T> = Vec::with_capacity(n_xhat);
        let mut rstd: Vec<T> = Vec::with_capacity(n_rstd);
        if members == 1 && row_blocks(batch, inp, out) && split_rows() {
            // One member: two blocks of rows, the second on the helper thread. Each row's
            // output is the same whichever block computes it (LayerNorm is per row, and the
            // gemm row split is bit for bit, see the tests).
            let b1 = batch / 2;
            let (y1, y2) = y.spare_capacity_mut()[..n_out].split_at_mut(b1 * out);
            let (xh1, xh2) = match keep {
                true => {
                    let (a, b) = xhat.spare_capacity_mut()[..n_xhat].split_at_mut(b1 * out);
                    (Some(a), Some(b))
                }
                false => (None, None),
            };
            let (rs1, rs2) = match keep {
                true => {
                    let (a, b) = rstd.spare_capacity_mut()[..n_rstd].split_at_mut(b1);
                    (Some(a), Some(b))
                }
                false => (None, None),
            };
            let (x1, x2) = x[..batch * inp].split_at(b1 * inp);
            let p1 = &p[..p_rows * out];
            run_pair(
                || self.fwd_member(b1, inp, out, x1, w, p1, y1, xh1, rs1),
                || self.fwd_member(batch - b1, inp, out, x2, w, p1, y2, xh2, rs2),
            );
        } else {
            self.fwd_members(
                d,
                x,
                w,
                p,
                &mut y,
                keep,
                &mut xhat.spare_capacity_mut()[..n_xhat],
                &mut rstd.spare_capacity_mut()[..n_rstd],
            );
        }
        // SAFETY: each member task (or row block) wrote its whole block of y (fwd_member's
        // matmul_uninit) and, when kept, every row's xhat and rstd.
        unsafe {
            y.set_len(n_out);
            xhat.set_len(n_xhat);
            rstd.set_len(n_rstd);
        }
        if keep {
            *self.cache.lock().unwrap_or_else(|e| e.into_inner()) = Some(T::wrap(xhat, rstd));
        }
        y
    }

    /// The forward's members, one task each ([`run_member_tasks`]), into the spare capacity
    /// of `y`.
    #[allow(clippy::too_many_arguments)]
    fn fwd_members<T: Real>(
        &self,
        d: DenseDims,
        x: &[T],
        w: &[T],
        p: &[T],
        y: &mut Vec<T>,
        keep: bool,
        xhat: &mut [MaybeUninit<T>],
        rstd: &mut [MaybeUninit<T>],
    ) {
        let DenseDims {
            members,
            batch,
            inp,
            out,
            shared_x,
            p_rows,
        } = d;
        let n_out = members * batch * out;
        let mut tasks: Vec<FwdTask<'_, T>> = Vec::with_capacity(members);
        let mut xh_chunks = xhat.chunks_mut(batch * out.max(1));
        let mut rs_chunks = rstd.chunks_mut(batch.max(1));
        for (e, ye) in uninit_blocks(y, n_out, batch * out).enumerate() {
            tasks.push((
                e,
                ye,
                if keep { xh_chunks.next() } else { None },
                if keep { rs_chunks.next() } else { None },
            ));
        }
        let task = |(e, ye, xhat_e, rstd_e): FwdTask<'_, T>| {
            let xe = if shared_x {
                x
            } else {
                &x[e * batch * inp..(e + 1) * batch * inp]
            };
            let we = &w[e * out * inp..(e + 1) * out * inp];
            let pe = &p[e * p_rows * out..(e + 1) * p_rows * out];
            self.fwd_member(batch, inp, out, xe, we, pe, ye, xhat_e, rstd_e);
        };
        run_member_tasks(members, tasks, task);
    }

    /// One member of the forward, written into the uninitialised block `ye`.
    /// The element-wise loops run compiled for AVX-512 where the CPU has it (the crate is
    /// built for the x86-64 baseline); gemm dispatches on its own.
    #[allow(clippy::too_many_arguments)]
    fn fwd_member<T: Real>(
        &self,
        batch: usize,
        inp: usize,
        out: usize,
        xe: &[T],
        we: &[T],
        pe: &[T],
        ye: &mut [MaybeUninit<T>],
        xhat_e: Option<&mut [MaybeUninit<T>]>,
        rstd_e: Option<&mut [MaybeUninit<T>]>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if has_avx512() {
            // SAFETY: the CPU has the features the function is compiled for.
            return unsafe { fwd_member_v4(self, batch, inp, out, xe, we, pe, ye, xhat_e, rstd_e) };
        }
        self.fwd_member_generic(batch, inp, out, xe, we, pe, ye, xhat_e, rstd_e)
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn fwd_member_generic<T: Real>(
        &self,
        batch: usize,
        inp: usize,
        out: usize,
        xe: &[T],
        we: &[T],
        pe: &[T],
        ye: &mut [MaybeUninit<T>],
        mut xhat_e: Option<&mut [MaybeUninit<T>]>,
        mut rstd_e: Option<&mut [MaybeUninit<T>]>,
    ) {
        // h = x W^T + b, transformed in place below, row by row (rows stay in L1).
        let ye = matmul_uninit(
            batch,
            out,
            inp,
            ye,
            Mat::rows(xe, inp),
            Mat::transposed(we, inp),
        );
        let bias = &pe[..out];
        if !self.layer_norm {
            for row in ye.chunks_exact_mut(out) {
                for (v, &b) in row.iter_mut().zip(bias) {
                    *v += b;
                }
                self.act.apply_slice(row);
            }
            return;
        }
        let inv_out = T::from_f64(1.0 / out as f64);
        let eps = T::from_f64(self.eps);
        let (gamma, beta) = (&pe[out..2 * out], &pe[2 * out..3 * out]);
        let mut scratch: Vec<MaybeUninit<T>> = if xhat_e.is_none() {
            vec![MaybeUninit::uninit(); out]
        } else {
            Vec::new()
        };
        for (b, row) in ye.chunks_exact_mut(out).enumerate() {
            for (v, &bb) in row.iter_mut().zip(bias) {
                *v += bb;
            }
            let mean = lane_sum(row) * inv_out;
            let var = lane_sum_sq_dev(row, mean) * inv_out;
            let r = T::one() / (var + eps).sqrt();
            if let Some(rs) = rstd_e.as_deref_mut() {
                rs[b].write(r);
            }
            let xh: &mut [MaybeUninit<T>] = match xhat_e.as_deref_mut() {
                Some(xh) => &mut xh[b * out..(b + 1) * out],
                None => &mut scratch,
            };
            for (xn, &v) in xh.iter_mut().zip(row.iter()) {
                xn.write((v - mean) * r);
            }
            // SAFETY: every element of this row's xh was written just above.
            let xh = unsafe { &*(xh as *const [MaybeUninit<T>] as *const [T]) };
            for ((v, &xn), (&g, &bb)) in row.iter_mut().zip(xh.iter()).zip(gamma.iter().zip(beta)) {
                *v = g * xn + bb;
            }
            self.act.apply_slice(row);
        }
    }

    fn fwd<T: Real + CacheVec>(&self, d: DenseDims, x: &[T], w: &[T], p: &[T]) -> Vec<T> {
        self.fwd_generic(d, x, w, p)
    }

    /// Returns `(dx, dW, dp)`, each only where asked for.
    #[allow(clippy::too_many_arguments)]
    fn bwd_impl<T: Real + CacheVec>(
        &self,
        d: DenseDims,
        x: &[T],
        w: &[T],
        p: &[T],
        y: &[T],
        dy: &[T],
        need: [bool; 3],
    ) -> CResult<Grads3<T>> {
        self.bwd_generic(d, x, w, p, y, dy, need)
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn bwd_generic<T: Real + CacheVec>(
        &self,
        d: DenseDims,
        x: &[T],
        w: &[T],
        p: &[T],
        y: &[T],
        dy: &[T],
        need: [bool; 3],
    ) -> CResult<Grads3<T>> {
        let DenseDims {
            members,
            batch,
            inp,
            out,
            shared_x,
            p_rows,
        } = d;
        let [need_x, need_w, need_p] = need;
        let guard = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        let cache = match (self.layer_norm, guard.as_ref()) {
            (false, _) => None,
            (true, Some(c)) => match T::unwrap(c) {
                Some(c) => Some(c),
                None => bail!("dense: cached statistics of another dtype"),
            },
            (true, None) => bail!("dense: backward without a forward"),
        };
        // dh: gradient w.r.t. the pre-normalisation h, [E, B, out] (scratch), written whole
        // by the members: no zero-fill.
        let n_dh = members * batch * out;
        let mut dh: Vec<T> = Vec::with_capacity(n_dh);
        let mut dp = need_p.then(|| vec![T::zero(); members * p_rows * out]);
        // dW and dx are written whole by gemm: no zero-fill. With a shared x, each member's
        // dx goes to its own block, summed below.
        let (n_dw, n_dx) = (members * out * inp, members * batch * inp);
        let mut dw: Option<Vec<T>> = need_w.then(|| Vec::with_capacity(n_dw));
        let mut dx: Option<Vec<T>> = need_x.then(|| Vec::with_capacity(n_dx));
        if members == 1 && row_blocks(batch, inp, out) {
            // One member: dh, dp and dx in two blocks of rows (the second on the helper
            // thread when allowed), then dW over all rows. The two blocks' dp are summed
            // whether or not a thread was free, so the result never depends on one.
            let b1 = batch / 2;
            let (dh1, dh2) = dh.spare_capacity_mut()[..n_dh].split_at_mut(b1 * out);
            let mut dp2 = dp.as_ref().map(|v| vec![T::zero(); v.len()]);
            let (dp1, dp2r) = (dp.as_deref_mut(), dp2.as_deref_mut());
            let (dx1, dx2) = match dx.as_mut() {
                Some(v) => {
                    let (a, b) = v.spare_capacity_mut()[..n_dx].split_at_mut(b1 * inp);
                    (Some(a), Some(b))
                }
                None => (None, None),
            };
            let (y1, y2) = y[..batch * out].split_at(b1 * out);
            let (g1, g2) = dy[..batch * out].split_at(b1 * out);
            let (c1, c2) = match cache {
                Some((xh, rs)) => {
                    let (xa, xb) = xh[..batch * out].split_at(b1 * out);
                    let (ra, rb) = rs[..batch].split_at(b1);
                    (Some((xa, ra)), Some((xb, rb)))
                }
                None => (None, None),
            };
            let p1 = &p[..p_rows * out];
            let b2 = batch - b1;
            run_pair(
                || self.bwd_member(b1, inp, out, x, w, p1, y1, g1, c1, dh1, dp1, None, dx1),
                || self.bwd_member(b2, inp, out, x, w, p1, y2, g2, c2, dh2, dp2r, None, dx2),
            );
            if let (Some(a), Some(b)) = (dp.as_mut(), dp2) {
                for (u, v) in a.iter_mut().zip(b) {
                    *u += v;
                }
            }
            // SAFETY: both blocks wrote every row of dh.
            unsafe { dh.set_len(n_dh) };
            if let Some(v) = dw.as_mut() {
                // dW (out x in) = dh^T (out x B) * x (B x in), split by rows of dW.
                matmul_uninit(
                    out,
                    inp,
                    batch,
                    &mut v.spare_capacity_mut()[..n_dw],
                    Mat::transposed(&dh, out),
                    Mat::rows(&x[..batch * inp], inp),
                );
            }
        } else {
            self.bwd_members(
                d,
                x,
                w,
                p,
                y,
                dy,
                cache,
                &mut dh.spare_capacity_mut()[..n_dh],
                dp.as_deref_mut(),
                dw.as_mut(),
                dx.as_mut(),
            );
        }
        // SAFETY: dW and dx were written whole (matmul_uninit), by the member tasks or the
        // row blocks.
        if let Some(v) = dw.as_mut() {
            unsafe { v.set_len(n_dw) };
        }
        if let Some(v) = dx.as_mut() {
            unsafe { v.set_len(n_dx) };
        }
        let dx = dx.map(|mut v| {
            if shared_x && members > 1 {
                let n = batch * inp;
                let (first, rest) = v.split_at_mut(n);
                for block in rest.chunks_exact(n) {
                    for (a, &b) in first.iter_mut().zip(block) {
                        *a += b;
                    }
                }
                v.truncate(n);
            }
            v
        });
        Ok((dx, dw, dp))
    }

    /// The backward's members, one task each ([`run_member_tasks`]); dW and dx go to the
    /// spare capacity of their vectors.
    #[allow(clippy::too_many_arguments)]
    fn bwd_members<T: Real>(
        &self,
        d: DenseDims,
        x: &[T],
        w: &[T],
        p: &[T],
        y: &[T],
        dy: &[T],
        cache: Option<(&[T], &[T])>,
        dh: &mut [MaybeUninit<T>],
        dp: Option<&mut [T]>,
        dw: Option<&mut Vec<T>>,
        dx: Option<&mut Vec<T>>,
    ) {
        let DenseDims {
            members,
            batch,
            inp,
            out,
            shared_x,
            p_rows,
        } = d;
        let (n_dw, n_dx) = (members * out * inp, members * batch * inp);
        let mut tasks = Vec::with_capacity(members);
        {
            let mut dp_it = dp.map(|v| v.chunks_mut(p_rows * out));
            let mut dw_it = dw.map(|v| uninit_blocks(v, n_dw, out * inp));
            let mut dx_it = dx.map(|v| uninit_blocks(v, n_dx, batch * inp));
            for (e, dhe) in dh.chunks_mut(batch * out).enumerate() {
                let dpe = dp_it.as_mut().and_then(|c| c.next());
                let dwe = dw_it.as_mut().and_then(|c| c.next());
                let dxe = dx_it.as_mut().and_then(|c| c.next());
                tasks.push((e, dhe, dpe, dwe, dxe));
            }
        }
        let task = |(e, dhe, dpe, dwe, dxe): BwdTask<'_, T>| {
            let span = e * batch * out..(e + 1) * batch * out;
            let xe = if shared_x {
                x
            } else {
                &x[e * batch * inp..(e + 1) * batch * inp]
            };
            let we = &w[e * out * inp..(e + 1) * out * inp];
            let pe = &p[e * p_rows * out..(e + 1) * p_rows * out];
            let cache_e =
                cache.map(|(xh, rs)| (&xh[span.clone()], &rs[e * batch..(e + 1) * batch]));
            self.bwd_member(
                batch,
                inp,
                out,
                xe,
                we,
                pe,
                &y[span.clone()],
                &dy[span],
                cache_e,
                dhe,
                dpe,
                dwe,
                dxe,
            );
        };
        run_member_tasks(members, tasks, task);
    }

    /// One member of the backward (see the module docs for the formulas); AVX-512 as
    /// [`DenseOp::fwd_member`].
    #[allow(clippy::too_many_arguments)]
    fn bwd_member<T: Real>(
        &self,
        batch: usize,
        inp: usize,
        out: usize,
        xe: &[T],
        we: &[T],
        pe: &[T],
        ye: &[T],
        dye: &[T],
        cache: Option<(&[T], &[T])>,
        dhe: &mut [MaybeUninit<T>],
        dpe: Option<&mut [T]>,
        dwe: Option<&mut [MaybeUninit<T>]>,
        dxe: Option<&mut [MaybeUninit<T>]>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if has_avx512() {
            // SAFETY: the CPU has the features the function is compiled for.
            return unsafe {
                bwd_member_v4(
                    self, batch, inp, out, xe, we, pe, ye, dye, cache, dhe, dpe, dwe, dxe,
                )
            };
        }
        self.bwd_member_generic(
            batch, inp, out, xe, we, pe, ye, dye, cache, dhe, dpe, dwe, dxe,
        )
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn bwd_member_generic<T: Real>(
        &self,
        batch: usize,
        inp: usize,
        out: usize,
        xe: &[T],
        we: &[T],
        pe: &[T],
        ye: &[T],
        dye: &[T],
        cache: Option<(&[T], &[T])>,
        dhe: &mut [MaybeUninit<T>],
        mut dpe: Option<&mut [T]>,
        dwe: Option<&mut [MaybeUninit<T>]>,
        dxe: Option<&mut [MaybeUninit<T>]>,
    ) {
        let inv_out = T::from_f64(1.0 / out as f64);
        match cache {
            Some((xhat_e, rstd_e)) => {
                let gamma = &pe[out..2 * out];
                let mut g = vec![T::zero(); out];
                for (b, &rs) in rstd_e.iter().enumerate().take(batch) {
                    let r = b * out..(b + 1) * out;
                    let (yr, dyr, xr) = (&ye[r.clone()], &dye[r.clone()], &xhat_e[r.clone()]);
                    // g = dz = dy * act'(y)
                    self.act.grad_slice(yr, dyr, &mut g);
                    if let Some(dpe) = dpe.as_deref_mut() {
                        let (dgamma, dbeta) = dpe[out..3 * out].split_at_mut(out);
                        for (((dga, dbe), &dz), &xn) in dgamma
                            .iter_mut()
                            .zip(dbeta.iter_mut())
                            .zip(g.iter())
                            .zip(xr)
                        {
                            *dga += dz * xn;
                            *dbe += dz;
                        }
                    }
                    // g = dz * gamma = d xhat
                    for (gj, &ga) in g.iter_mut().zip(gamma) {
                        *gj *= ga;
                    }
                    let mean_g = lane_sum(&g) * inv_out;
                    let mean_gx = lane_dot(&g, xr) * inv_out;
                    for ((dh, &gj), &xn) in dhe[r].iter_mut().zip(g.iter()).zip(xr) {
                        dh.write(rs * (gj - mean_g - xn * mean_gx));
                    }
                }
            }
            None => self.act.grad_slice_uninit(ye, dye, dhe),
        }
        // SAFETY: every row of dhe was written just above.
        let dhe = unsafe { &*(dhe as *const [MaybeUninit<T>] as *const [T]) };
        if let Some(dpe) = dpe {
            let dbias = &mut dpe[..out];
            for row in dhe.chunks_exact(out) {
                for (db, &v) in dbias.iter_mut().zip(row) {
                    *db += v;
                }
            }
        }
        if let Some(dwe) = dwe {
            // dW_e (out x in) = dh_e^T (out x B) * x_e (B x in)
            matmul_uninit(
                out,
                inp,
                batch,
                dwe,
                Mat::transposed(dhe, out),
                Mat::rows(xe, inp),
            );
        }
        if let Some(dxe) = dxe {
            // dx_e (B x in) = dh_e (B x out) * W_e (out x in)
            matmul_uninit(
                batch,
                inp,
                out,
                dxe,
                Mat::rows(dhe, out),
                Mat::rows(we, inp),
            );
        }
    }
}

thread_local! {
    /// Set inside a member task: gemm then stays on its thread.
    static IN_MEMBER_TASK: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs one task per member of a fused layer, on parallel threads when there is more than one
/// member and more than one thread allowed ([`set_num_threads`]); gemm then runs on one
/// thread inside each task: coarse tasks, little synchronisation, and the calling thread
/// takes one of them.
fn run_member_tasks<I: Send>(members: usize, tasks: Vec<I>, f: impl Fn(I) + Sync + Send) {
    let in_task = |t: I| {
        let was = IN_MEMBER_TASK.with(|c| c.replace(true));
        f(t);
        IN_MEMBER_TASK.with(|c| c.set(was));
    };
    if members > 1 && num_threads() == 2 {
        // Two threads: the caller takes the first half of the members, the spinning helper
        // thread the second (rayon's futex wake-ups ate the whole gain, see crate::pool).
        let mut first = tasks;
        let second = first.split_off(first.len().div_ceil(2));
        let in_task = &in_task;
        crate::pool::join(
            || first.into_iter().for_each(in_task),
            move || second.into_iter().for_each(in_task),
        );
    } else if members > 1 && num_threads() > 2 {
        // The caller runs the first member itself; the others go to rayon's pool.
        let in_task = &in_task;
        rayon::in_place_scope(|scope| {
            let mut tasks = tasks.into_iter();
            let first = tasks.next();
            for t in tasks {
                scope.spawn(move |_| in_task(t));
            }
            if let Some(t) = first {
                in_task(t);
            }
        });
    } else {
        tasks.into_iter().for_each(f);
    }
}

/// Whether the CPU has the AVX-512 subset the kernels are compiled for (cached by std).
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn has_avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512vl")
        && std::arch::is_x86_feature_detected!("avx512dq")
        && std::arch::is_x86_feature_detected!("avx512bw")
        && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn fwd_member_v4<T: Real>(
    op: &DenseOp,
    batch: usize,
    inp: usize,
    out: usize,
    xe: &[T],
    we: &[T],
    pe: &[T],
    ye: &mut [MaybeUninit<T>],
    xhat_e: Option<&mut [MaybeUninit<T>]>,
    rstd_e: Option<&mut [MaybeUninit<T>]>,
) {
    op.fwd_member_generic(batch, inp, out, xe, we, pe, ye, xhat_e, rstd_e)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn bwd_member_v4<T: Real>(
    op: &DenseOp,
    batch: usize,
    inp: usize,
    out: usize,
    xe: &[T],
    we: &[T],
    pe: &[T],
    ye: &[T],
    dye: &[T],
    cache: Option<(&[T], &[T])>,
    dhe: &mut [MaybeUninit<T>],
    dpe: Option<&mut [T]>,
    dwe: Option<&mut [MaybeUninit<T>]>,
    dxe: Option<&mut [MaybeUninit<T>]>,
) {
    op.bwd_member_generic(
        batch, inp, out, xe, we, pe, ye, dye, cache, dhe, dpe, dwe, dxe,
    )
}

impl CustomOp3 for DenseOp {
    fn name(&self) -> &'static str {
        "liayn-dense"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let d = dense_dims(l1.shape(), l2.shape(), l3.shape(), self.layer_norm)?;
        let shape = Shape::from((d.members, d.batch, d.out));
        let out = match (s1, s2, s3) {
            (CpuStorage::F32(..), CpuStorage::F32(..), CpuStorage::F32(..)) => {
                let y = self.fwd::<f32>(
                    d,
                    cpu_storage_slice(s1, l1)?,
                    cpu_storage_slice(s2, l2)?,
                    cpu_storage_slice(s3, l3)?,
                );
                CpuStorage::F32(y)
            }
            (CpuStorage::F64(..), CpuStorage::F64(..), CpuStorage::F64(..)) => {
                let y = self.fwd::<f64>(
                    d,
                    cpu_storage_slice(s1, l1)?,
                    cpu_storage_slice(s2, l2)?,
                    cpu_storage_slice(s3, l3)?,
                );
                CpuStorage::F64(y)
            }
            _ => bail!("dense: f32 or f64 operands of one dtype expected"),
        };
        Ok((out, shape))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        p: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let need = [x.track_op(), w.track_op(), p.track_op()];
        let d = dense_dims(x.shape(), w.shape(), p.shape(), self.layer_norm)?;
        let dy = dy.contiguous()?;
        let (xs, xl) = x.storage_and_layout();
        let (ws, wl) = w.storage_and_layout();
        let (ps, pl) = p.storage_and_layout();
        let (ys, yl) = y.storage_and_layout();
        let (gs, gl) = dy.storage_and_layout();
        macro_rules! run {
            ($t:ty) => {{
                let (dx, dw, dp) = self.bwd_impl::<$t>(
                    d,
                    cpu_slice(&xs, xl)?,
                    cpu_slice(&ws, wl)?,
                    cpu_slice(&ps, pl)?,
                    cpu_slice(&ys, yl)?,
                    cpu_slice(&gs, gl)?,
                    need,
                )?;
                let dev = Device::Cpu;
                (
                    dx.map(|v| Tensor::from_vec(v, x.shape(), &dev))
                        .transpose()?,
                    dw.map(|v| Tensor::from_vec(v, w.shape(), &dev))
                        .transpose()?,
                    dp.map(|v| Tensor::from_vec(v, p.shape(), &dev))
                        .transpose()?,
                )
            }};
        }
        Ok(match x.dtype() {
            DType::F32 => run!(f32),
            DType::F64 => run!(f64),
            dt => bail!("dense: unsupported dtype {dt:?}"),
        })
    }
}

/// One layer's `(dW, dp)` blocks for the tape-free backward: `dW` written whole, `dp`
/// accumulated into.
pub(crate) type LayerGrads<'a, T> = (&'a mut [MaybeUninit<T>], &'a mut [T]);

/// One member's layer of a stacked MLP, as the tape-free passes see it.
pub(crate) struct MemberLayer<'a, T> {
    /// `[out, in]`.
    pub w: &'a [T],
    /// `[3, out]` (bias, gamma, beta) with LayerNorm, `[1, out]` (bias) without.
    pub p: &'a [T],
    pub inp: usize,
    pub out: usize,
    pub layer_norm: bool,
    pub act: Activation,
}

impl<T> MemberLayer<'_, T> {
    fn op(&self) -> DenseOp {
        DenseOp {
            act: self.act,
            layer_norm: self.layer_norm,
            eps: LAYER_NORM_EPS,
            keep_cache: false,
            cache: Mutex::new(None),
        }
    }
}

/// What one member's forward keeps for its backward: each layer's output and, with
/// LayerNorm, its `(xhat, rstd)`.
pub(crate) struct MemberTape<T> {
    outs: Vec<Vec<T>>,
    caches: Vec<Option<(Vec<T>, Vec<T>)>>,
}

impl<T> MemberTape<T> {
    /// The last layer's output, `[B, out]`.
    pub fn output(&self) -> &[T] {
        self.outs.last().map_or(&[], Vec::as_slice)
    }
}

/// One member's forward through `layers` on `x` (`[B, in]`), on the calling thread, by the
/// same kernels as [`dense`] (so the same values, bit for bit).
pub(crate) fn member_forward<T: Real>(
    layers: &[MemberLayer<'_, T>],
    x: &[T],
    batch: usize,
) -> MemberTape<T> {
    let mut tape = MemberTape {
        outs: Vec::with_capacity(layers.len()),
        caches: Vec::with_capacity(layers.len()),
    };
    for (l, layer) in layers.iter().enumerate() {
        let (inp, out) = (layer.inp, layer.out);
        let input = if l == 0 { x } else { &tape.outs[l - 1] };
        let mut y: Vec<T> = Vec::with_capacity(batch * out);
        let (mut xhat, mut rstd) = match layer.layer_norm {
            true => (Vec::with_capacity(batch * out), Vec::with_capacity(batch)),
            false => (Vec::new(), Vec::new()),
        };
        let ln = layer.layer_norm;
        layer.op().fwd_member(
            batch,
            inp,
            out,
            &input[..batch * inp],
            layer.w,
            layer.p,
            &mut y.spare_capacity_mut()[..batch * out],
            ln.then(|| &mut xhat.spare_capacity_mut()[..batch * out]),
            ln.then(|| &mut rstd.spare_capacity_mut()[..batch]),
        );
        // SAFETY: fwd_member wrote y whole, and every row's xhat and rstd with LayerNorm.
        unsafe {
            y.set_len(batch * out);
            if ln {
                xhat.set_len(batch * out);
                rstd.set_len(batch);
            }
        }
        tape.outs.push(y);
        tape.caches.push(ln.then_some((xhat, rstd)));
    }
    tape
}

/// One member's backward from `dy`, the cotangent of its output. With `grads`, writes
/// each layer's `dW` into `grads[l].0` (`[out, in]`, written whole) and adds its `dp` to
/// `grads[l].1` (`[rows, out]`, zeroed by the caller); without, no parameter gradient is
/// formed (a frozen network). Returns the gradient to `x` when `need_dx` is set.
pub(crate) fn member_backward<T: Real>(
    layers: &[MemberLayer<'_, T>],
    x: &[T],
    batch: usize,
    tape: &MemberTape<T>,
    dy: Vec<T>,
    mut grads: Option<&mut [LayerGrads<'_, T>]>,
    need_dx: bool,
) -> Option<Vec<T>> {
    let mut dy = dy;
    for (l, layer) in layers.iter().enumerate().rev() {
        let (inp, out) = (layer.inp, layer.out);
        let input = if l == 0 { x } else { &tape.outs[l - 1] };
        let cache = tape.caches[l]
            .as_ref()
            .map(|(xh, rs)| (xh.as_slice(), rs.as_slice()));
        let want_dx = l > 0 || need_dx;
        let mut dh: Vec<T> = Vec::with_capacity(batch * out);
        let mut dx: Vec<T> = Vec::with_capacity(if want_dx { batch * inp } else { 0 });
        let (dw, dp) = match grads.as_deref_mut() {
            Some(g) => {
                let (dw, dp) = &mut g[l];
                (Some(&mut **dw), Some(&mut **dp))
            }
            None => (None, None),
        };
        layer.op().bwd_member(
            batch,
            inp,
            out,
            &input[..batch * inp],
            layer.w,
            layer.p,
            &tape.outs[l],
            &dy,
            cache,
            &mut dh.spare_capacity_mut()[..batch * out],
            dp,
            dw,
            want_dx.then(|| &mut dx.spare_capacity_mut()[..batch * inp]),
        );
        if !want_dx {
            return None;
        }
        // SAFETY: bwd_member wrote dx whole (matmul_uninit).
        unsafe { dx.set_len(batch * inp) };
        dy = dx;
    }
    need_dx.then_some(dy)
}

/// One fused layer, `act(LN(x W^T + b))` for `E` stacked members (see the module docs).
///
/// On the CPU this is the fused custom op; elsewhere, [`dense_reference`].
pub fn dense(
    x: &Tensor,
    w: &Tensor,
    p: &Tensor,
    layer_norm: bool,
    act: Activation,
) -> Result<Tensor> {
    let d = dense_dims(x.shape(), w.shape(), p.shape(), layer_norm)?;
    // Other devices, and empty batches (no work, and chunking by zero is not allowed).
    if !x.device().is_cpu() || d.batch == 0 || d.inp == 0 || d.out == 0 {
        return dense_reference(x, w, p, layer_norm, act);
    }
    let keep_cache = x.track_op() || w.track_op() || p.track_op();
    let op = DenseOp {
        act,
        layer_norm,
        eps: LAYER_NORM_EPS,
        keep_cache,
        cache: Mutex::new(None),
    };
    let (x, w, p) = (x.contiguous()?, w.contiguous()?, p.contiguous()?);
    Ok(if keep_cache {
        x.apply_op3(&w, &p, op)?
    } else {
        x.apply_op3_no_bwd(&w, &p, &op)?
    })
}

/// [`dense`] from differentiable candle primitives: slower, any device, and the
/// reference the fused op is tested against.
pub fn dense_reference(
    x: &Tensor,
    w: &Tensor,
    p: &Tensor,
    layer_norm: bool,
    act: Activation,
) -> Result<Tensor> {
    let d = dense_dims(x.shape(), w.shape(), p.shape(), layer_norm)?;
    let x3 = if d.shared_x {
        x.unsqueeze(0)?.broadcast_as((d.members, d.batch, d.inp))?
    } else {
        x.clone()
    };
    let row = |i: usize| p.narrow(1, i, 1); // [E, 1, out]
    let h = x3.matmul(&w.transpose(1, 2)?)?.broadcast_add(&row(0)?)?;
    let z = if layer_norm {
        layer_norm_reference(&h, &row(1)?, &row(2)?, LAYER_NORM_EPS)?
    } else {
        h
    };
    act.apply(&z)
}

/// LayerNorm over the last dimension from differentiable primitives:
/// `gamma * (h - mean) / sqrt(var + eps) + beta`, biased variance (as PyTorch).
pub fn layer_norm_reference(h: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Result<Tensor> {
    let last = h.rank() - 1;
    let mean = h.mean_keepdim(last)?;
    let c = h.broadcast_sub(&mean)?;
    let var = c.sqr()?.mean_keepdim(last)?;
    let xhat = c.broadcast_div(&(var + eps)?.sqrt()?)?;
    Ok(xhat.broadcast_mul(gamma)?.broadcast_add(beta)?)
}

/// `act'(z)` read from the activation's output `y = act(z)` (same sign as `z`), as a constant
/// tensor: 1 where `y > 0`, else 0 (ReLU) or the slope (LeakyReLU). One pass on the CPU.
pub fn activation_mask(y: &Tensor, act: Activation) -> Result<Tensor> {
    if !y.device().is_cpu() {
        return act.derivative(y);
    }
    struct MaskOp(Activation);
    impl candle_core::CustomOp1 for MaskOp {
        fn name(&self) -> &'static str {
            "liayn-activation-mask"
        }
        fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> CResult<(CpuStorage, Shape)> {
            fn run<T: Real>(act: Activation, y: &[T]) -> Vec<T> {
                let ones = vec![T::one(); y.len()];
                let mut m = vec![T::zero(); y.len()];
                act.grad_slice(y, &ones, &mut m);
                m
            }
            let out = match s {
                CpuStorage::F32(_) => CpuStorage::F32(run(self.0, cpu_storage_slice(s, l)?)),
                CpuStorage::F64(_) => CpuStorage::F64(run(self.0, cpu_storage_slice(s, l)?)),
                _ => bail!("activation mask: f32 or f64 expected"),
            };
            Ok((out, l.shape().clone()))
        }
    }
    Ok(y.detach().contiguous()?.apply_op1_no_bwd(&MaskOp(act))?)
}

/// In-place `dst = (1 - tau) * dst + tau * src` (Polyak averaging of target networks).
pub(crate) struct PolyakOp {
    pub tau: f64,
}

impl InplaceOp2 for PolyakOp {
    fn name(&self) -> &'static str {
        "liayn-polyak"
    }

    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dl: &Layout,
        src: &CpuStorage,
        sl: &Layout,
    ) -> candle_core::Result<()> {
        fn run<T: Real>(dst: &mut [T], src: &[T], tau: f64) {
            let (a, b) = (T::from_f64(1.0 - tau), T::from_f64(tau));
            for (d, &s) in dst.iter_mut().zip(src) {
                *d = a * *d + b * s;
            }
        }
        let (Some((ds, de)), Some((ss, se))) = (dl.contiguous_offsets(), sl.contiguous_offsets())
        else {
            bail!("polyak: contiguous tensors expected")
        };
        if de - ds != se - ss {
            bail!("polyak: size mismatch")
        }
        match (dst, src) {
            (CpuStorage::F32(d), CpuStorage::F32(s)) => run(&mut d[ds..de], &s[ss..se], self.tau),
            (CpuStorage::F64(d), CpuStorage::F64(s)) => run(&mut d[ds..de], &s[ss..se], self.tau),
            _ => bail!("polyak: f32 or f64 operands of one dtype expected"),
        }
        Ok(())
    }
}

/// `sum(t^2)` of a tensor as f64, without building a graph (fast path on the CPU).
pub fn sum_sq(t: &Tensor) -> Result<f64> {
    if t.device().is_cpu() && t.is_contiguous() {
        let (s, l) = t.storage_and_layout();
        match t.dtype() {
            DType::F32 => return Ok(sum_sq_dispatch(cpu_slice::<f32>(&s, l)?)),
            DType::F64 => return Ok(sum_sq_dispatch(cpu_slice::<f64>(&s, l)?)),
            _ => {}
        }
    }
    Ok(t.detach()
        .to_dtype(DType::F64)?
        .sqr()?
        .sum_all()?
        .to_scalar::<f64>()?)
}

/// `sum v_i^2` accumulated in f64 over `LANES` lanes (vectorisable).
#[inline(always)]
fn sum_sq_lanes<T: Real>(v: &[T]) -> f64 {
    let mut acc = [0f64; LANES];
    let chunks = v.chunks_exact(LANES);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..LANES {
            let x = c[i].to_f64();
            acc[i] += x * x;
        }
    }
    rest.iter().map(|x| x.to_f64() * x.to_f64()).sum::<f64>() + acc.iter().sum::<f64>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
unsafe fn sum_sq_v4<T: Real>(v: &[T]) -> f64 {
    sum_sq_lanes(v)
}

fn sum_sq_dispatch<T: Real>(v: &[T]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { sum_sq_v4(v) };
    }
    sum_sq_lanes(v)
}

/// `sum(a * b)` of two tensors of one shape as f64, without building a graph.
pub fn dot(a: &Tensor, b: &Tensor) -> Result<f64> {
    Ok(a.detach()
        .to_dtype(DType::F64)?
        .mul(&b.detach().to_dtype(DType::F64)?)?
        .sum_all()?
        .to_scalar::<f64>()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;
    use candle_core::Var;

    struct Case {
        members: usize,
        shared_x: bool,
        layer_norm: bool,
        act: Activation,
    }

    fn vars(c: &Case, seed: u64) -> (Var, Var, Var, Tensor) {
        let (b, inp, out) = (5, 4, 6);
        let mut r = rng(seed);
        let x = if c.shared_x {
            randn(&[b, inp], 1.0, &mut r)
        } else {
            randn(&[c.members, b, inp], 1.0, &mut r)
        };
        let w = randn(&[c.members, out, inp], 0.7, &mut r);
        let rows = if c.layer_norm { 3 } else { 1 };
        // gamma around 1 so the LayerNorm scale is exercised but not degenerate.
        let p = (randn(&[c.members, rows, out], 0.3, &mut r) + 0.5).unwrap();
        let cot = randn(&[c.members, b, out], 1.0, &mut r);
        (
            Var::from_tensor(&x).unwrap(),
            Var::from_tensor(&w).unwrap(),
            Var::from_tensor(&p).unwrap(),
            cot,
        )
    }

    fn cases() -> Vec<Case> {
        vec![
            Case {
                members: 2,
                shared_x: true,
                layer_norm: true,
                act: Activation::Relu,
            },
            Case {
                members: 1,
                shared_x: true,
                layer_norm: false,
                act: Activation::LeakyRelu(0.1),
            },
            Case {
                members: 2,
                shared_x: false,
                layer_norm: true,
                act: Activation::Identity,
            },
            Case {
                members: 3,
                shared_x: false,
                layer_norm: false,
                act: Activation::Relu,
            },
        ]
    }

    #[test]
    fn fused_dense_matches_reference_values_and_gradients() {
        for (i, c) in cases().iter().enumerate() {
            let (x, w, p, cot) = vars(c, 10 + i as u64);
            let y = dense(&x, &w, &p, c.layer_norm, c.act).unwrap();
            let y_ref = dense_reference(&x, &w, &p, c.layer_norm, c.act).unwrap();
            assert_close(&to_vec(&y), &to_vec(&y_ref), 1e-12, 1e-10, "dense values");
            let g = (y * &cot).unwrap().sum_all().unwrap().backward().unwrap();
            let g_ref = (y_ref * &cot)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for (v, name) in [(&x, "dx"), (&w, "dW"), (&p, "dp")] {
                let a = to_vec(g.get(v.as_tensor()).unwrap());
                let b = to_vec(g_ref.get(v.as_tensor()).unwrap());
                assert_close(&a, &b, 1e-11, 1e-9, &format!("case {i} {name}"));
            }
        }
    }

    /// The member-parallel path (2 threads) gives the sequential results.
    #[test]
    fn member_parallel_path_matches_reference() {
        with_num_threads(2, member_parallel_cases)
    }

    fn member_parallel_cases() {
        for (i, c) in cases().iter().enumerate().filter(|(_, c)| c.members > 1) {
            let (x, w, p, cot) = vars(c, 60 + i as u64);
            let y = dense(&x, &w, &p, c.layer_norm, c.act).unwrap();
            let y_ref = dense_reference(&x, &w, &p, c.layer_norm, c.act).unwrap();
            assert_close(
                &to_vec(&y),
                &to_vec(&y_ref),
                1e-12,
                1e-10,
                "parallel values",
            );
            let g = (y * &cot).unwrap().sum_all().unwrap().backward().unwrap();
            let g_ref = (y_ref * &cot)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for v in [&x, &w, &p] {
                let (a, b) = (
                    to_vec(g.get(v.as_tensor()).unwrap()),
                    to_vec(g_ref.get(v.as_tensor()).unwrap()),
                );
                assert_close(&a, &b, 1e-11, 1e-9, &format!("parallel case {i}"));
            }
        }
    }

    /// A layer's values and gradients are the same bits at 1 and 2 threads, for one member
    /// (two blocks of rows on two threads) and for two (one member per thread), f32, with a
    /// batch and widths large enough that every split is taken.
    #[test]
    fn one_and_two_threads_give_the_same_bits() {
        for &(members, layer_norm, act) in &[
            (1usize, true, Activation::Relu),
            (1, false, Activation::LeakyRelu(0.1)),
            (2, true, Activation::Relu),
        ] {
            let mut r = rng(70 + members as u64);
            let f = |t: Tensor| t.to_dtype(DType::F32).unwrap();
            let (b, inp, out) = (256, 200, 200); // 20 MFLOP: every split is taken
            let x = Var::from_tensor(&f(randn(&[b, inp], 1.0, &mut r))).unwrap();
            let w = Var::from_tensor(&f(randn(&[members, out, inp], 0.2, &mut r))).unwrap();
            let rows = if layer_norm { 3 } else { 1 };
            let p = Var::from_tensor(&f(
                (randn(&[members, rows, out], 0.3, &mut r) + 0.5).unwrap()
            ))
            .unwrap();
            let cot = f(randn(&[members, b, out], 1.0, &mut r));
            let run = |threads: usize| {
                with_num_threads(threads, || {
                    let y = dense(&x, &w, &p, layer_norm, act).unwrap();
                    let g = (&y * &cot).unwrap().sum_all().unwrap().backward().unwrap();
                    let mut bits: Vec<Vec<u32>> =
                        vec![y.flatten_all().unwrap().to_vec1::<f32>().unwrap()]
                            .into_iter()
                            .chain([&x, &w, &p].iter().map(|v| {
                                g.get(v.as_tensor())
                                    .unwrap()
                                    .flatten_all()
                                    .unwrap()
                                    .to_vec1::<f32>()
                                    .unwrap()
                            }))
                            .map(|v| v.iter().map(|x| x.to_bits()).collect())
                            .collect();
                    bits.shrink_to_fit();
                    bits
                })
            };
            assert!(
                run(1) == run(2),
                "{members} member(s): 1 and 2 threads differ"
            );
        }
    }

    /// The two-thread row split computes each element as the same dot product as one gemm
    /// over all rows: bit for bit, for the layouts the layers use (row-major and transposed
    /// operands), so a thread count or a busy helper never changes a result.
    #[test]
    fn a_product_split_in_two_row_blocks_is_bit_identical_to_one_gemm() {
        let mut r = rng(5);
        for &(m, n, k, lhs_t, rhs_t) in &[
            (256usize, 300usize, 400usize, false, true),
            (300, 400, 256, true, false),
            (256, 400, 300, false, false),
            (255, 17, 64, false, true),
        ] {
            let a: Vec<f32> = to_vec(&randn(&[m * k], 1.0, &mut r))
                .iter()
                .map(|&v| v as f32)
                .collect();
            let b: Vec<f32> = to_vec(&randn(&[k * n], 1.0, &mut r))
                .iter()
                .map(|&v| v as f32)
                .collect();
            let lhs = if lhs_t {
                Mat::transposed(&a, m)
            } else {
                Mat::rows(&a, k)
            };
            let rhs = if rhs_t {
                Mat::transposed(&b, k)
            } else {
                Mat::rows(&b, n)
            };
            let mut whole = Vec::with_capacity(m * n);
            let whole = matmul_rows(m, n, k, whole.spare_capacity_mut(), lhs, rhs).to_vec();
            let m1 = m / 2;
            let mut top = Vec::with_capacity(m1 * n);
            let top = matmul_rows(m1, n, k, top.spare_capacity_mut(), lhs, rhs).to_vec();
            let lhs_bottom = Mat {
                data: &lhs.data[m1 * lhs.rs..],
                ..lhs
            };
            let mut bottom = Vec::with_capacity((m - m1) * n);
            let bottom =
                matmul_rows(m - m1, n, k, bottom.spare_capacity_mut(), lhs_bottom, rhs).to_vec();
            let split: Vec<u32> = top.iter().chain(&bottom).map(|v| v.to_bits()).collect();
            let one: Vec<u32> = whole.iter().map(|v| v.to_bits()).collect();
            assert!(split == one, "{m}x{n}x{k}: the split differs from one gemm");
        }
    }

    #[test]
    fn layer_norm_backward_matches_finite_differences() {
        // Identity and LeakyReLU keep the loss smooth enough for central differences.
        for (i, act) in [Activation::Identity, Activation::LeakyRelu(0.1)]
            .into_iter()
            .enumerate()
        {
            let c = Case {
                members: 2,
                shared_x: true,
                layer_norm: true,
                act,
            };
            let (x, w, p, cot) = vars(&c, 30 + i as u64);
            let loss = || {
                dense(&x, &w, &p, true, act)
                    .unwrap()
                    .mul(&cot)
                    .unwrap()
                    .sum_all()
                    .unwrap()
            };
            let g = loss().backward().unwrap();
            let value = || loss().to_scalar::<f64>().unwrap();
            for (v, name) in [(&x, "dx"), (&w, "dW"), (&p, "dp")] {
                let fd = finite_diff(v, 1e-6, value);
                let an = to_vec(g.get(v.as_tensor()).unwrap());
                assert_close(&an, &fd, 1e-6, 1e-5, &format!("{act:?} {name}"));
            }
        }
    }

    #[test]
    fn constant_arguments_get_no_gradient() {
        let c = Case {
            members: 2,
            shared_x: true,
            layer_norm: true,
            act: Activation::Relu,
        };
        let (x, w, p, cot) = vars(&c, 40);
        let wd = w.as_detached_tensor();
        let y = dense(&x, &wd, &p.as_detached_tensor(), true, c.act).unwrap();
        let g = (y * &cot).unwrap().sum_all().unwrap().backward().unwrap();
        assert!(g.get(&wd).is_none());
        let gx = to_vec(g.get(x.as_tensor()).unwrap());
        let y_ref = dense_reference(&x, &w, &p, true, c.act).unwrap();
        let g_ref = (y_ref * &cot)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert_close(
            &gx,
            &to_vec(g_ref.get(x.as_tensor()).unwrap()),
            1e-11,
            1e-9,
            "dx",
        );
    }

    #[test]
    fn f32_forward_agrees_with_f64() {
        let c = Case {
            members: 2,
            shared_x: true,
            layer_norm: true,
            act: Activation::Relu,
        };
        let (x, w, p, _) = vars(&c, 50);
        let y64 = to_vec(&dense(&x, &w, &p, true, c.act).unwrap());
        let f = |t: &Var| t.as_tensor().to_dtype(DType::F32).unwrap();
        let y32 = to_vec(&dense(&f(&x), &f(&w), &f(&p), true, c.act).unwrap());
        assert_close(&y32, &y64, 1e-5, 1e-4, "f32 vs f64");
    }

    #[test]
    fn empty_batch_gives_an_empty_output() {
        let c = Case {
            members: 2,
            shared_x: true,
            layer_norm: true,
            act: Activation::Relu,
        };
        let (_, w, p, _) = vars(&c, 70);
        let x = Tensor::zeros((0, 4), DType::F64, &Device::Cpu).unwrap();
        assert_eq!(dense(&x, &w, &p, true, c.act).unwrap().dims(), &[2, 0, 6]);
    }

    #[test]
    fn sum_sq_matches_a_naive_sum_with_a_ragged_tail() {
        let v: Vec<f64> = (0..37).map(|i| (i as f64 - 11.0) * 0.37).collect();
        let want: f64 = v.iter().map(|x| x * x).sum();
        let t64 = Tensor::new(v.as_slice(), &Device::Cpu).unwrap();
        assert!((sum_sq(&t64).unwrap() - want).abs() < 1e-9 * want);
        let t32 = t64.to_dtype(DType::F32).unwrap();
        assert!((sum_sq(&t32).unwrap() - want).abs() < 1e-5 * want);
        // Non-contiguous input takes the tensor path.
        let m = Tensor::new(&[[1.0f32, 2.0], [3.0, 4.0]], &Device::Cpu)
            .unwrap()
            .t()
            .unwrap();
        assert_eq!(sum_sq(&m).unwrap(), 30.0);
    }

    #[test]
    fn polyak_moves_target_by_tau() {
        let t = Tensor::new(&[1.0f32, 2.0, 3.0], &Device::Cpu).unwrap();
        let s = Tensor::new(&[3.0f32, 2.0, -1.0], &Device::Cpu).unwrap();
        t.inplace_op2(&s, &PolyakOp { tau: 0.25 }).unwrap();
        assert_eq!(t.to_vec1::<f32>().unwrap(), vec![1.5, 2.0, 2.0]);
    }

    #[test]
    fn matmul_handles_transposed_operands() {
        // [[1,2],[3,4]] * [[5,6],[7,8]]^T = [[17,23],[39,53]]
        let a = [1.0f64, 2.0, 3.0, 4.0];
        let b = [5.0f64, 6.0, 7.0, 8.0];
        let mut c = [MaybeUninit::<f64>::uninit(); 4];
        let c = matmul_uninit(2, 2, 2, &mut c, Mat::rows(&a, 2), Mat::transposed(&b, 2));
        assert_eq!(c, [17.0, 23.0, 39.0, 53.0]);
        // k = 0: zeros, written without reading.
        let mut z = [MaybeUninit::<f64>::uninit(); 4];
        assert_eq!(
            matmul_uninit(2, 2, 0, &mut z, Mat::rows(&a, 0), Mat::rows(&b, 2)),
            [0.0; 4]
        );
    }
}
