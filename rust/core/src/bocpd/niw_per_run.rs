//! The NIW model's second storage, for a detector that keeps few runs (the pruned default):
//! each run on its own, young runs in whitened low rank and older ones as a Cholesky factor of
//! their own.
//!
//! Why: a pruned posterior in many dimensions holds one or two mature runs plus the few young
//! ones the lag's grace period spares (`BocpdOptions::lag`). Stored across the lanes of a block
//! they share one factor-sized block that streams through the cache every frame (91 KB at
//! d = 50), although the young runs hold only a handful of observations.
//!
//! *Young* runs (fewer than [`YOUNG`] observations) live in the prior's whitened coordinates
//! `y = L0^-1 x` (`L0 L0^T` = the prior scale): a run of n observations has scale
//! `L0 (I + V V^T) L0^T`, where column i of V (d x n) is `sqrt(kappa_i / (kappa_i + 1))` times
//! observation i's residual from the run's mean before it. With `C C^T = I + V^T V` (n x n,
//! Woodbury), the predictive's Mahalanobis term of a residual r is `|r|^2 - |C^-1 V^T r|^2`
//! and `log det` grows by `2 ln C_nn`: O(n d) per run per frame instead of O(d^2). Absorbing r
//! appends `sqrt(kappa / (kappa + 1)) r` to V and one row to C, and the vector `g = C^-1 V^T r`
//! that the predictive needed gives that row: the same economy as the full kernel's, in which the
//! Mahalanobis term is the log-determinant increment.
//!
//! A run that reaches [`YOUNG`] observations is *promoted*: its factor is rebuilt from the
//! prior's by the rank-one updates the full kernel would have made (once per surviving run;
//! few runs live that long). From then on a single-run kernel updates it with the block
//! kernel's scheme (the fused forward solve and rank-one update, scaled columns), vectorised
//! down each column instead of across runs; see [`PerRun`] for its layout and [`rank_one`]
//! for what keeps its column-to-column recurrence short.
//!
//! Both representations give the block layout's posterior to rounding (~1e-15 relative; the
//! tests compare them step by step and against a direct O(d^3) predictive).

use super::model::{FrameLanes, LANES, Lanes, Simd};
use super::niw::as_doubles;
use super::simd::{self, Vector};
use crate::special::ln_positive;

/// Observations a run holds in low rank before it gets a factor of its own.
pub const YOUNG: usize = 8;

/// Where a young run's statistics sit, in [`Lanes`], for vectors of `chunks` lanes (d values
/// and zeros): `[whitened mean | V's YOUNG columns | C by rows (YOUNG (YOUNG + 1) / 2 values, each
/// diagonal entry stored as its inverse), then log det]`.
#[derive(Debug, Clone, Copy)]
struct YoungLayout {
    chunks: usize,
}

impl YoungLayout {
    fn v(self, j: usize) -> usize {
        self.chunks * (1 + j)
    }
    fn c(self) -> usize {
        self.v(YOUNG)
    }
    /// Index of log det among the doubles from [`Self::c`] on.
    const LOGDET: usize = YOUNG * (YOUNG + 1) / 2;
    fn len(self) -> usize {
        self.c() + (Self::LOGDET + 1).div_ceil(LANES)
    }
}

/// How frames are whitened: the prior factor is often diagonal (standardised signals).
#[derive(Debug, Clone)]
enum Whitening {
    /// `1 / L0_kk`.
    Diagonal(Vec<f64>),
    /// `1 / L0_kk` and `L0` packed by columns.
    Triangular {
        inv_diag: Vec<f64>,
        packed: Vec<f64>,
    },
}

/// The per-run layout: where a mature run's statistics sit, the prior in the forms both kinds
/// of run start from, and scratch.
///
/// A mature run is `[mean (d) | 1/L_kk (d) | column scales s (d) | log det (1)]`, padded to a
/// whole number of [`Lanes`], then its factor's columns (`L[:, k] = s_k M[:, k]`, as in the block
/// layout) in *row chunks*: column k holds the chunks of 8 rows from the one containing row k
/// down, rows above the diagonal (and beyond d) zero. Every column then updates the residual
/// in the same 8-row chunks as the column before, which can stay in registers (and, beyond 64
/// dimensions, in memory, each store is forwarded to the next column's load of the same chunk:
/// columns starting one row lower would overlap two earlier stores and stall on every column).
/// The padding costs 40% more memory than packed columns at d = 50 (15 against 10 KB).
#[derive(Debug, Clone)]
pub struct PerRun {
    d: usize,
    kappa0: f64,
    whitening: Whitening,
    /// `L0` packed by columns, for promotions.
    l0: Vec<f64>,
    /// `L0^-1 mean0`, and `log det` of the prior scale.
    white_mean: Vec<f64>,
    prior_logdet: f64,
    /// The prior as a mature run.
    mature_prior: Vec<Lanes>,
    /// Lanes of a mature run's header, and each column's first chunk after it.
    header: usize,
    columns: Vec<usize>,
    /// Lanes one run's slot takes (young or mature).
    slot: usize,
    young: YoungLayout,
    /// The frame whitened (zero beyond d); a residual; a mature run's residual in chunks; a
    /// young run copied aside while it is promoted.
    y: Vec<Lanes>,
    r: Vec<f64>,
    w: Vec<Lanes>,
    /// `b_k` along a rank-one update's columns.
    bs: Vec<f64>,
    young_copy: Vec<Lanes>,
    /// Per count of a young run.
    counts: [Count; YOUNG],
}

impl PerRun {
    /// Whether the layout pays at dimension d: below, a block of the lane layout stays in L1
    /// anyway.
    pub fn worth_it(d: usize) -> bool {
        d >= 16
    }

    /// `prior_slot`: the prior as a scaled Cholesky factor, one run (`NiwModel`'s
    /// `cholesky_prior`).
    pub fn new(d: usize, kappa0: f64, prior_slot: &[f64]) -> Self {
        let mean = &prior_slot[..d];
        let inv_diag = prior_slot[d..2 * d].to_vec();
        let prior_logdet = prior_slot[3 * d];
        let l0 = prior_slot[3 * d + 1..].to_vec();
        let diagonal = {
            let mut off = 0;
            (0..d).all(|k| {
                let below = l0[off + 1..off + d - k].iter().all(|&v| v == 0.0);
                off += d - k;
                below
            })
        };
        let whitening = if diagonal {
            Whitening::Diagonal(inv_diag.clone())
        } else {
            Whitening::Triangular {
                inv_diag: inv_diag.clone(),
                packed: l0.clone(),
            }
        };
        let mut white_mean = vec![0.0; d];
        whiten(&whitening, mean, &mut vec![0.0; d], &mut white_mean);

        let chunks = d.div_ceil(LANES);
        let header = (3 * d + 1).div_ceil(LANES);
        let mut columns = Vec::with_capacity(d);
        let mut next = header;
        for k in 0..d {
            columns.push(next);
            next += chunks - k / LANES;
        }
        let mut mature_prior = vec![Lanes::ZERO; next];
        {
            let head = as_doubles(&mut mature_prior[..header]);
            head[..3 * d + 1].copy_from_slice(&prior_slot[..3 * d + 1]);
        }
        let mut off = 0;
        for (k, &first) in columns.iter().enumerate() {
            let flat = as_doubles(&mut mature_prior[first..]);
            let top = k - k / LANES * LANES;
            flat[top..top + d - k].copy_from_slice(&l0[off..off + d - k]);
            off += d - k;
        }
        let young = YoungLayout { chunks };
        let slot = next.max(young.len());
        Self {
            d,
            kappa0,
            whitening,
            l0,
            white_mean,
            prior_logdet,
            mature_prior,
            header,
            columns,
            slot,
            young,
            y: vec![Lanes::ZERO; chunks],
            r: vec![0.0; d],
            w: vec![Lanes::ZERO; chunks],
            bs: vec![0.0; d + 1],
            counts: std::array::from_fn(|n| Count::new(kappa0 + n as f64)),
            young_copy: vec![Lanes::ZERO; young.len()],
        }
    }

    /// Lanes of a block in this layout: [`LANES`] slots, one run each.
    pub fn block_len(&self) -> usize {
        LANES * self.slot
    }

    /// A lane's slot starting over as a young run with no observations.
    pub fn write_prior(&self, block: &mut [Lanes], lane: usize) {
        self.write_young_prior(&mut block[lane * self.slot..(lane + 1) * self.slot]);
    }

    fn write_young_prior(&self, slot: &mut [Lanes]) {
        let mean = as_doubles(&mut slot[..self.young.chunks]);
        mean.fill(0.0);
        mean[..self.d].copy_from_slice(&self.white_mean);
        as_doubles(&mut slot[self.young.c()..])[YoungLayout::LOGDET] = self.prior_logdet;
    }

    /// One frame `x` through every run of a block: per lane with a run, the log-determinant
    /// before the frame and `u = ln(1 + q kappa / (kappa + 1))` (q the Mahalanobis term),
    /// written to `before` and `u`.
    pub fn frame(
        &mut self,
        simd: Simd,
        block: &mut [Lanes],
        frame: &FrameLanes,
        x: &[f64],
        before: &mut [f64; LANES],
        u: &mut [f64; LANES],
    ) {
        let kernels = match simd {
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => AVX512,
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => AVX2,
            _ => PORTABLE,
        };
        // SAFETY: `simd` comes from `detect_simd`, which checked the kernels' features (the
        // portable ones need none).
        unsafe { (kernels.frame)(self, block, frame, x, before, u) }
    }
}

/// The frame's pass, compiled once per instruction set as [`Kernels::frame`] (`mul_add` is one
/// fused instruction where FMA is enabled and the same rounding elsewhere); the runs' steps are
/// the `kernels` of that instruction set.
///
/// # Safety
/// The CPU must support the instruction set `kernels` were compiled for.
#[inline(always)]
unsafe fn frame_any(
    p: &mut PerRun,
    block: &mut [Lanes],
    frame: &FrameLanes,
    x: &[f64],
    before: &mut [f64; LANES],
    u: &mut [f64; LANES],
    kernels: Kernels,
) {
    let d = p.d;
    let young = p.young;
    // Promotions first: they need all of `p`'s scratch.
    for (lane, n) in frame.counts.iter().enumerate() {
        if *n == Some(YOUNG) {
            // SAFETY: the caller guarantees the kernels' CPU features.
            unsafe { (kernels.promote)(p, &mut block[lane * p.slot..(lane + 1) * p.slot]) };
        }
    }
    // Each lane's slot, split off one after the other (`chunks_exact_mut` would divide by the
    // slot's length, and the compiler turned its loop into a gather and scatters).
    let mut slots: [Option<&mut [Lanes]>; LANES] = Default::default();
    let mut rest = block;
    for (slot, n) in slots.iter_mut().zip(&frame.counts) {
        let (this, tail) = std::mem::take(&mut rest).split_at_mut(p.slot);
        rest = tail;
        if n.is_some() {
            *slot = Some(this);
        }
    }
    // The young runs' steps wait in a queue, taken one at a time between the column groups
    // of a mature run's update: that update is one long chain of dependent instructions, and
    // the young steps, independent of it, fill the cycles it leaves idle.
    let mut queue = [(0, 0); LANES];
    let mut queued = 0;
    for (lane, n) in frame.counts.iter().enumerate() {
        if let Some(n) = *n
            && n < YOUNG
        {
            queue[queued] = (lane, n);
            queued += 1;
        }
    }
    if queued > 0 {
        whiten(&p.whitening, x, &mut p.r, &mut as_doubles(&mut p.y)[..d]);
        if let Some(lane) = frame.fresh {
            p.write_young_prior(
                slots[lane]
                    .as_deref_mut()
                    .expect("a fresh lane holds a run"),
            );
        }
    }
    // Per lane, the argument of u's log (1 for lanes without a run): the logs, and the young
    // runs' inverse square roots, are taken for all lanes at once after the pass, off each
    // run's chain of dependent instructions.
    let mut grown = [1.0; LANES];
    let mut mature: [Option<(&mut [Lanes], usize)>; LANES] = Default::default();
    for (lane, n) in frame.counts.iter().enumerate() {
        if let Some(n) = *n
            && n >= YOUNG
        {
            mature[lane] = slots[lane].take().map(|slot| (slot, n));
        }
    }
    let mut queue = YoungQueue {
        queue,
        queued,
        slots,
        y: &p.y,
        ..YoungQueue::empty(kernels.young, young, p.counts)
    };
    let mut scratch = MatureScratch {
        d,
        header: p.header,
        columns: &p.columns,
        w: &mut p.w,
        bs: &mut p.bs,
    };
    for (lane, m) in mature.iter_mut().enumerate() {
        if let Some((slot, n)) = m {
            let kappa = p.kappa0 + *n as f64;
            // SAFETY: the caller guarantees the kernels' CPU features.
            let (b, g) = unsafe { (kernels.mature)(&mut scratch, slot, kappa, x, &mut queue) };
            before[lane] = b;
            grown[lane] = g;
        }
    }
    // Whatever the mature runs left (all of it without one).
    while queue.next < queued {
        queue.step_next();
    }
    let YoungQueue {
        queue,
        mut slots,
        before: queue_before,
        grown: queue_grown,
        ..
    } = queue;
    for &(lane, _) in &queue[..queued] {
        before[lane] = queue_before[lane];
        grown[lane] = queue_grown[lane];
    }
    let mut inv_root = [0.0; LANES];
    for ((u, r), g) in u.iter_mut().zip(&mut inv_root).zip(grown) {
        *u = ln_positive(g);
        *r = 1.0 / g.sqrt();
    }
    for &(lane, n) in &queue[..queued] {
        let slot = slots[lane]
            .as_deref_mut()
            .expect("a young lane holds a run");
        finish_young(slot, young, n, u[lane], inv_root[lane]);
    }
    for (lane, m) in mature.iter_mut().enumerate() {
        if let Some((slot, _)) = m {
            as_doubles(slot)[3 * d] += u[lane];
        }
    }
}

/// [`frame_any`], compiled for one instruction set.
type FrameStep =
    unsafe fn(&mut PerRun, &mut [Lanes], &FrameLanes, &[f64], &mut [f64; LANES], &mut [f64; LANES]);

/// One young step, compiled for one instruction set (see [`young_step_of`]).
type YoungStep = unsafe fn(&mut [Lanes], YoungLayout, usize, Count, &[Lanes]) -> (f64, f64);

/// [`mature_step`], compiled for one instruction set.
type MatureStep =
    unsafe fn(&mut MatureScratch, &mut [Lanes], f64, &[f64], &mut YoungQueue) -> (f64, f64);

/// A frame's pass and the steps of a frame that are not inlined into it, each compiled for one
/// instruction set: a young run's step (called between a mature run's column groups), the
/// mature step and a promotion (inlined, their code swelled the pass: its prologue spilled
/// every kernel variant's bounds on every call).
#[derive(Clone, Copy)]
struct Kernels {
    frame: FrameStep,
    young: YoungStep,
    mature: MatureStep,
    promote: unsafe fn(&mut PerRun, &mut [Lanes]),
}

/// `$name`: the [`Kernels`] of vector type `$vector`, compiled with `$features` (none for the
/// portable vector).
macro_rules! kernels {
    ($name:ident, $vector:ty $(, $features:literal)?) => {
        const $name: Kernels = {
            $(#[target_feature(enable = $features)])?
            unsafe fn frame(
                p: &mut PerRun,
                block: &mut [Lanes],
                lanes: &FrameLanes,
                x: &[f64],
                before: &mut [f64; LANES],
                u: &mut [f64; LANES],
            ) {
                // SAFETY: the caller checked the features.
                unsafe { frame_any(p, block, lanes, x, before, u, $name) }
            }

            $(#[target_feature(enable = $features)])?
            #[inline(never)]
            unsafe fn young(
                slot: &mut [Lanes],
                layout: YoungLayout,
                n: usize,
                count: Count,
                y: &[Lanes],
            ) -> (f64, f64) {
                // SAFETY: the caller checked the features.
                unsafe { young_step_of::<$vector>(slot, layout, n, count, y) }
            }

            $(#[target_feature(enable = $features)])?
            #[inline(never)]
            unsafe fn mature(
                scratch: &mut MatureScratch,
                slot: &mut [Lanes],
                kappa: f64,
                x: &[f64],
                between: &mut YoungQueue,
            ) -> (f64, f64) {
                // SAFETY: the caller checked the features.
                unsafe { mature_step::<$vector>(scratch, slot, kappa, x, between) }
            }

            $(#[target_feature(enable = $features)])?
            #[inline(never)]
            unsafe fn promote(p: &mut PerRun, slot: &mut [Lanes]) {
                // SAFETY: the caller checked the features.
                unsafe { self::promote::<$vector>(p, slot) }
            }

            Kernels {
                frame,
                young,
                mature,
                promote,
            }
        };
    };
}

#[cfg(target_arch = "x86_64")]
kernels!(AVX512, simd::Avx512, "avx512f,avx2,fma");
#[cfg(target_arch = "x86_64")]
kernels!(AVX2, simd::Avx2, "avx2,fma");
kernels!(PORTABLE, simd::Portable);

/// A frame's young runs waiting for their step, which [`rank_one`] takes one at a time
/// between its column groups: a mature run's update is one long chain of dependent
/// instructions, and the young steps, independent of it, fill the cycles it leaves idle. The
/// step is a call (not inlined at every group: that multiplied the build time many times).
struct YoungQueue<'a> {
    step: YoungStep,
    queue: [(usize, usize); LANES],
    queued: usize,
    next: usize,
    slots: [Option<&'a mut [Lanes]>; LANES],
    layout: YoungLayout,
    counts: [Count; YOUNG],
    y: &'a [Lanes],
    before: [f64; LANES],
    grown: [f64; LANES],
}

impl YoungQueue<'_> {
    /// A queue with nothing in it.
    fn empty(step: YoungStep, layout: YoungLayout, counts: [Count; YOUNG]) -> Self {
        Self {
            step,
            queue: [(0, 0); LANES],
            queued: 0,
            next: 0,
            slots: Default::default(),
            layout,
            counts,
            y: &[],
            before: [0.0; LANES],
            grown: [1.0; LANES],
        }
    }

    /// The next young run's step, if one waits.
    #[inline(always)]
    fn step_next(&mut self) {
        if self.next < self.queued {
            let (lane, n) = self.queue[self.next];
            self.next += 1;
            let slot = self.slots[lane]
                .as_deref_mut()
                .expect("a young lane holds a run");
            // SAFETY: `step` was chosen by `frame`, for this CPU's features.
            let (b, g) = unsafe { (self.step)(slot, self.layout, n, self.counts[n], self.y) };
            self.before[lane] = b;
            self.grown[lane] = g;
        }
    }
}

/// `out = L0^-1 x`; a triangular `L0` takes `residual` (d) as the solve's scratch.
#[inline(always)]
fn whiten(whitening: &Whitening, x: &[f64], residual: &mut [f64], out: &mut [f64]) {
    match whitening {
        Whitening::Diagonal(inv) => {
            for ((o, xi), i) in out.iter_mut().zip(x).zip(inv) {
                *o = xi * i;
            }
        }
        Whitening::Triangular { inv_diag, packed } => {
            residual.copy_from_slice(x);
            let x = residual;
            let d = x.len();
            let mut off = 0;
            for k in 0..d {
                let z = x[k] * inv_diag[k];
                out[k] = z;
                for (xi, l) in x[k + 1..].iter_mut().zip(&packed[off + 1..off + d - k]) {
                    *xi = (-z).mul_add(*l, *xi);
                }
                off += d - k;
            }
        }
    }
}

/// What a young run of n observations needs of its count: `kappa / (kappa + 1)`, its square
/// root and `1 / (kappa + 1)`, with `kappa = kappa0 + n`.
#[derive(Debug, Clone, Copy)]
struct Count {
    beta: f64,
    root: f64,
    inv_kp1: f64,
}

impl Count {
    fn new(kappa: f64) -> Self {
        let kp1 = kappa + 1.0;
        let beta = kappa / kp1;
        Self {
            beta,
            root: beta.sqrt(),
            inv_kp1: 1.0 / kp1,
        }
    }
}

/// [`young_step`] for a run of `n` observations, each count compiled on its own (its loops then
/// have fixed lengths and no branches that vary from run to run).
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[inline(always)]
unsafe fn young_step_of<V: Vector>(
    slot: &mut [Lanes],
    layout: YoungLayout,
    n: usize,
    count: Count,
    y: &[Lanes],
) -> (f64, f64) {
    const _: () = assert!(YOUNG == 8, "one arm per count below YOUNG");
    // SAFETY: the caller guarantees V's CPU features.
    unsafe {
        match n {
            0 => young_step::<V, 0>(slot, layout, count, y),
            1 => young_step::<V, 1>(slot, layout, count, y),
            2 => young_step::<V, 2>(slot, layout, count, y),
            3 => young_step::<V, 3>(slot, layout, count, y),
            4 => young_step::<V, 4>(slot, layout, count, y),
            5 => young_step::<V, 5>(slot, layout, count, y),
            6 => young_step::<V, 6>(slot, layout, count, y),
            _ => young_step::<V, 7>(slot, layout, count, y),
        }
    }
}

/// A young run of `N` observations (see the module's docs) judges and absorbs the whitened
/// frame `y`. Returns the log-determinant before the frame and `1 + beta q`, whose log and
/// inverse square root [`finish_young`] stores.
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[cfg_attr(not(debug_assertions), inline(always))]
unsafe fn young_step<V: Vector, const N: usize>(
    slot: &mut [Lanes],
    layout: YoungLayout,
    count: Count,
    y: &[Lanes],
) -> (f64, f64) {
    let n = N;
    let chunks = layout.chunks;
    let (mean, rest) = slot.split_at_mut(chunks);
    let (v, rest) = rest.split_at_mut(YOUNG * chunks);
    let (older, newest) = v.split_at_mut(n * chunks);
    // One pass: the residual r (kept in registers), |r|^2, V^T r, V's new column sqrt(beta) r
    // and the mean's update.
    let (rr, vtr) = unsafe {
        let (root, inv_kp1) = (V::splat(count.root), V::splat(count.inv_kp1));
        let zero = V::splat(0.0);
        let (mut rr, mut vtr) = (zero, [zero; N]);
        for (i, ((m, vn), yc)) in mean
            .iter_mut()
            .zip(&mut newest[..chunks])
            .zip(y)
            .enumerate()
        {
            let mo = V::load(m);
            let r = V::load(yc).sub(mo);
            root.mul(r).store(vn);
            r.fma(inv_kp1, mo).store(m);
            rr = r.fma(r, rr);
            for (j, acc) in vtr.iter_mut().enumerate() {
                *acc = V::load(&older[j * chunks + i]).fma(r, *acc);
            }
        }
        (rr.sum(), vtr)
    };
    let c = as_doubles(rest);
    // g = C^-1 V^T r by forward substitution, row by row.
    let mut g = [0.0; YOUNG];
    let mut gg = 0.0;
    for j in 0..n {
        let row = &c[j * (j + 1) / 2..j * (j + 1) / 2 + j + 1];
        // SAFETY: the caller guarantees V's CPU features.
        let mut s = unsafe { vtr[j].sum() };
        for (cji, gi) in row[..j].iter().zip(&g[..j]) {
            s = (-cji).mul_add(*gi, s);
        }
        g[j] = s * row[j];
        gg = g[j].mul_add(g[j], gg);
    }
    let q = (rr - gg).max(0.0);
    let grown = count.beta.mul_add(q, 1.0);
    // C's new row: (sqrt(beta) g, sqrt(1 + beta q)); its diagonal, stored inverted, and the
    // log-determinant wait for `finish_young`.
    let row = &mut c[n * (n + 1) / 2..n * (n + 1) / 2 + n];
    for (cj, gj) in row.iter_mut().zip(&g) {
        *cj = count.root * gj;
    }
    (c[YoungLayout::LOGDET], grown)
}

/// The rest of [`young_step`] for a run of `n` observations, given `u = ln(1 + beta q)` and
/// `1 / sqrt(1 + beta q)`: C's new diagonal entry and the log-determinant.
#[inline(always)]
fn finish_young(slot: &mut [Lanes], layout: YoungLayout, n: usize, u: f64, inv_root: f64) {
    let c = as_doubles(&mut slot[layout.c()..]);
    c[n * (n + 1) / 2 + n] = inv_root;
    c[YoungLayout::LOGDET] += u;
}

/// Rebuilds a young run of [`YOUNG`] observations as a mature one: the prior's factor takes
/// the rank-one updates `(L0 v_i)(L0 v_i)^T` of V's columns (`Psi = L0 (I + V V^T) L0^T`), the
/// mean is `L0` times the whitened mean, and the log-determinant carries over.
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[inline(always)]
unsafe fn promote<V: Vector>(p: &mut PerRun, slot: &mut [Lanes]) {
    let d = p.d;
    let len = p.young_copy.len();
    p.young_copy.copy_from_slice(&slot[..len]);
    let young = as_doubles(&mut p.young_copy);
    let layout = p.young;
    slot[..p.mature_prior.len()].copy_from_slice(&p.mature_prior);
    let (mean, logdet, mut f) = mature_parts(slot, d, p.header, &p.columns);
    let mut nothing = YoungQueue::empty(PORTABLE.young, layout, p.counts);
    for i in 0..YOUNG {
        let v = &young[LANES * layout.v(i)..LANES * layout.v(i) + d];
        times_prior_factor(&p.whitening, &p.l0, v, &mut p.r);
        let w = as_doubles(&mut p.w);
        w.fill(0.0);
        w[..d].copy_from_slice(&p.r);
        // SAFETY: the caller guarantees V's CPU features.
        unsafe { rank_one::<V>(&mut f, &mut p.w, &mut p.bs, 1.0, &mut nothing) };
    }
    times_prior_factor(&p.whitening, &p.l0, &young[..d], mean);
    *logdet = young[LANES * layout.c() + YoungLayout::LOGDET];
}

/// `out = L0 v`, `L0` packed by columns (a diagonal one read on its diagonal only).
#[inline(always)]
fn times_prior_factor(whitening: &Whitening, l0: &[f64], v: &[f64], out: &mut [f64]) {
    let d = v.len();
    if let Whitening::Diagonal(_) = whitening {
        let mut off = 0;
        for (k, (o, vk)) in out.iter_mut().zip(v).enumerate() {
            *o = l0[off] * vk;
            off += d - k;
        }
        return;
    }
    out.fill(0.0);
    let mut off = 0;
    for (k, vk) in v.iter().enumerate() {
        for (o, l) in out[k..].iter_mut().zip(&l0[off..off + d - k]) {
            *o = l.mul_add(*vk, *o);
        }
        off += d - k;
    }
}

/// A mature run judges and absorbs the frame `x`, with the block kernel's arithmetic
/// (`niw::absorb`) for one run. Returns the log-determinant before the frame and `b_d / b_0`,
/// whose log the caller adds to it.
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[inline(always)]
unsafe fn mature_step<V: Vector>(
    scratch: &mut MatureScratch,
    slot: &mut [Lanes],
    kappa: f64,
    x: &[f64],
    between: &mut YoungQueue,
) -> (f64, f64) {
    let d = scratch.d;
    let (mean, logdet, mut f) = mature_parts(slot, d, scratch.header, scratch.columns);
    let kp1 = kappa + 1.0;
    let inv_kp1 = 1.0 / kp1;
    let w = as_doubles(scratch.w);
    for ((wi, mi), xi) in w.iter_mut().zip(mean.iter_mut()).zip(x) {
        let r = xi - *mi;
        *wi = r;
        *mi = r.mul_add(inv_kp1, *mi);
    }
    w[d..].fill(0.0);
    let b0 = kp1 / kappa;
    // SAFETY: the caller guarantees V's CPU features.
    let b = unsafe { rank_one::<V>(&mut f, scratch.w, scratch.bs, b0, between) };
    (*logdet, b / b0)
}

/// What [`mature_step`] needs of [`PerRun`]: the layout and the scratch of a rank-one update.
struct MatureScratch<'a> {
    d: usize,
    header: usize,
    columns: &'a [usize],
    w: &'a mut [Lanes],
    bs: &'a mut [f64],
}

/// The fused forward solve and rank-one update `L L^T += w w^T / b0` of a mature run's factor
/// (`niw::absorb` for one run, the rows in chunks of 8; `columns[k] - header` is column k's
/// first chunk in `cols`); `w` (zero beyond d) is consumed and `bs` (d + 1) is scratch.
/// Returns `b_d = b0 + |L^-1 w|^2`.
///
/// Column k: `z_k = w_k / L_kk`, every row below loses `z_k s_k M[:, k]`, and `M[:, k] =
/// z_k w + b_k s_k M[:, k]` (the new scale `1 / sqrt(b_k b_{k+1})` is set once all columns
/// are done). Rows above the
/// diagonal in a column's first chunk keep their zeros, which keeps the spent rows of `w`
/// out of every later column. Up to 64 dimensions `w` lives in registers throughout (a chunk
/// kept in memory is stored and read back by every column, a latency that then adds up along
/// the columns).
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[inline(always)]
unsafe fn rank_one<V: Vector>(
    f: &mut Factor,
    w: &mut [Lanes],
    bs: &mut [f64],
    b0: f64,
    between: &mut YoungQueue,
) -> f64 {
    // SAFETY: the caller guarantees V's CPU features.
    let b = unsafe {
        match w.len() {
            1 => in_registers::<V, 1>(f, w, bs, b0, between),
            2 => in_registers::<V, 2>(f, w, bs, b0, between),
            3 => in_registers::<V, 3>(f, w, bs, b0, between),
            4 => in_registers::<V, 4>(f, w, bs, b0, between),
            5 => in_registers::<V, 5>(f, w, bs, b0, between),
            6 => in_registers::<V, 6>(f, w, bs, b0, between),
            7 => in_registers::<V, 7>(f, w, bs, b0, between),
            8 => in_registers::<V, 8>(f, w, bs, b0, between),
            _ => in_memory::<V>(f, w, bs, b0, between),
        }
    };
    finish(f, bs, b);
    b
}

/// The new scales and diagonals of [`rank_one`]'s columns, given `b_k` in `bs` and `b_d`: they
/// wait for nothing later in the pass, so they are computed at the end, all at once, their
/// square roots and divisions eight to an instruction.
#[inline(always)]
fn finish(f: &mut Factor, bs: &mut [f64], b: f64) {
    let d = f.scales.len();
    bs[d] = b;
    for (k, (s, inv)) in f.scales.iter_mut().zip(f.inv_diag.iter_mut()).enumerate() {
        let t = 1.0 / (bs[k] * bs[k + 1]).sqrt();
        *s = t;
        *inv *= bs[k] * t;
    }
}

/// A mature run's slot as its mean, log-determinant and factor.
fn mature_parts<'a>(
    slot: &'a mut [Lanes],
    d: usize,
    header: usize,
    columns: &'a [usize],
) -> (&'a mut [f64], &'a mut f64, Factor<'a>) {
    let (head, cols) = slot.split_at_mut(header);
    let (mean, rest) = as_doubles(head).split_at_mut(d);
    let (inv_diag, rest) = rest.split_at_mut(d);
    let (scales, rest) = rest.split_at_mut(d);
    let factor = Factor {
        inv_diag,
        scales,
        cols,
        columns,
        header,
    };
    (mean, &mut rest[0], factor)
}

/// A mature run's factor, as [`rank_one`] takes it.
struct Factor<'a> {
    inv_diag: &'a mut [f64],
    scales: &'a mut [f64],
    cols: &'a mut [Lanes],
    columns: &'a [usize],
    header: usize,
}

/// What column k of [`rank_one`] needs besides `w`, given `1 / L_kk`, `s_k` and the chunk
/// holding row k: `z_k`, `w_k` and `b_k s_k`, broadcast, and `-(s_k / L_kk)`, by which `M[:, k]`
/// is scaled before the rows below lose `w_k` times it (scaling the column rather than `w_k`
/// keeps the multiplication off the chain that runs from column to column through `w`).
/// Records `b_k` in `b_k` and advances `b`.
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[inline(always)]
unsafe fn column<V: Vector>(
    inv_k: f64,
    s_k: f64,
    row: usize,
    top: V,
    b_k: &mut f64,
    b: &mut f64,
) -> (V, V, V, V) {
    // SAFETY: the caller guarantees V's CPU features.
    unsafe {
        let w_k = top.broadcast_lane(row);
        let z = w_k.mul(V::splat(inv_k));
        let z_k = z.first();
        *b_k = *b;
        let c = V::splat(*b * s_k);
        *b = z_k.mul_add(z_k, *b);
        (z, w_k, c, V::splat(-(inv_k * s_k)))
    }
}

/// [`rank_one`] with `w` in `W` registers; returns `b_d`.
///
/// Inlined (into the instruction set's wrapper, which the vectors need) only in optimised
/// builds: unoptimised, the one function all counts and chunk groups would inline into keeps
/// every one's locals apart and overflows a test thread's stack.
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[cfg_attr(not(debug_assertions), inline(always))]
unsafe fn in_registers<V: Vector, const W: usize>(
    f: &mut Factor,
    w: &[Lanes],
    bs: &mut [f64],
    b0: f64,
    between: &mut YoungQueue,
) -> f64 {
    let mut b = b0;
    // SAFETY: the caller guarantees V's CPU features.
    unsafe {
        let mut reg = [V::splat(0.0); W];
        for (r, wc) in reg.iter_mut().zip(w) {
            *r = V::load(wc);
        }
        // One group per chunk of columns, each with its chunk index a constant, so that the
        // compiler keeps `reg` in registers.
        macro_rules! groups {
            ($($j:literal)*) => {$(
                if $j < W {
                    group::<V, W, $j>(f, &mut reg, bs, &mut b);
                    between.step_next();
                }
            )*};
        }
        groups!(0 1 2 3 4 5 6 7);
    }
    b
}

/// Columns `8 J0 .. 8 J0 + 7` of [`in_registers`].
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[cfg_attr(not(debug_assertions), inline(always))]
unsafe fn group<V: Vector, const W: usize, const J0: usize>(
    f: &mut Factor,
    reg: &mut [V; W],
    bs: &mut [f64],
    b: &mut f64,
) {
    if J0 >= W {
        return;
    }
    let (k0, k1) = (J0 * LANES, f.scales.len().min((J0 + 1) * LANES));
    // The group's columns are contiguous, W - J0 chunks each.
    let len = W - J0;
    let start = f.columns[k0] - f.header;
    let cols = &mut f.cols[start..start + (k1 - k0) * len];
    let factor = f.inv_diag[k0..k1].iter().zip(&f.scales[k0..k1]);
    for (row, ((col, (&inv_k, &s_k)), b_k)) in cols
        .chunks_exact_mut(len)
        .zip(factor)
        .zip(&mut bs[k0..k1])
        .enumerate()
    {
        // SAFETY: the caller guarantees V's CPU features.
        unsafe {
            let (z, w_k, c, e) = column::<V>(inv_k, s_k, row, reg[J0], b_k, b);
            let mo = V::load(&col[0]);
            z.fma(reg[J0], c.mul(mo))
                .keep_below(row, mo)
                .store(&mut col[0]);
            reg[J0] = w_k.fma(mo.mul(e), reg[J0]);
            for j in J0 + 1..W {
                let mo = V::load(&col[j - J0]);
                z.fma(reg[j], c.mul(mo)).store(&mut col[j - J0]);
                reg[j] = w_k.fma(mo.mul(e), reg[j]);
            }
        }
    }
}

/// [`rank_one`] with `w` in memory (beyond 64 dimensions), the same arithmetic as
/// [`in_registers`]; returns `b_d`.
///
/// # Safety
/// The CPU must support `V`'s instructions.
#[inline(always)]
unsafe fn in_memory<V: Vector>(
    f: &mut Factor,
    w: &mut [Lanes],
    bs: &mut [f64],
    b0: f64,
    between: &mut YoungQueue,
) -> f64 {
    let mut b = b0;
    let chunks = w.len();
    for (k, &first) in f.columns.iter().enumerate() {
        if k % LANES == 0 && k > 0 {
            between.step_next();
        }
        let chunk = k / LANES;
        // SAFETY: the caller guarantees V's CPU features.
        unsafe {
            let top = V::load(&w[chunk]);
            let (inv_k, s_k) = (f.inv_diag[k], f.scales[k]);
            let (z, w_k, c, e) = column::<V>(inv_k, s_k, k % LANES, top, &mut bs[k], &mut b);
            let first = first - f.header;
            let col = &mut f.cols[first..first + chunks - chunk];
            for (j, (m, wc)) in col.iter_mut().zip(&mut w[chunk..]).enumerate() {
                let (mo, wo) = (V::load(m), V::load(wc));
                let new = z.fma(wo, c.mul(mo));
                if j == 0 {
                    new.keep_below(k % LANES, mo)
                } else {
                    new
                }
                .store(m);
                w_k.fma(mo.mul(e), wo).store(wc);
            }
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bocpd::model::detect_simd;
    use crate::bocpd::{NiwModel, NiwPrior};

    fn frames(d: usize, n: usize) -> Vec<f64> {
        (0..n * d)
            .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.3 + if i / d > n / 2 { 1.0 } else { 0.0 })
            .collect()
    }

    /// A mature run of dimension d after `n` frames, through [`mature_step`] or with `w` kept in
    /// memory, and every u on the way.
    fn mature_after<V: Vector>(d: usize, n: usize, in_mem: bool) -> (Vec<Lanes>, Vec<f64>) {
        let model = NiwModel::new(NiwPrior::default_for(d).unwrap());
        let mut p = PerRun::new(d, 0.1, model.cholesky_prior());
        let mut slot = p.mature_prior.clone();
        let xs = frames(d, n);
        let mut us = Vec::new();
        let mut nothing = YoungQueue::empty(PORTABLE.young, p.young, p.counts);
        for (i, x) in xs.chunks(d).enumerate() {
            let kappa = 0.1 + i as f64;
            // SAFETY: the tests only run the vectors this CPU supports.
            let u = unsafe {
                if in_mem {
                    let (mean, logdet, mut f) = mature_parts(&mut slot, d, p.header, &p.columns);
                    let w = as_doubles(&mut p.w);
                    for ((wi, mi), xi) in w.iter_mut().zip(mean.iter_mut()).zip(x) {
                        let r = xi - *mi;
                        *wi = r;
                        *mi = r.mul_add(1.0 / (kappa + 1.0), *mi);
                    }
                    w[d..].fill(0.0);
                    let b0 = (kappa + 1.0) / kappa;
                    let b = in_memory::<V>(&mut f, &mut p.w, &mut p.bs, b0, &mut nothing);
                    finish(&mut f, &mut p.bs, b);
                    *logdet += (b / b0).ln();
                    (b / b0).ln()
                } else {
                    let mut scratch = MatureScratch {
                        d,
                        header: p.header,
                        columns: &p.columns,
                        w: &mut p.w,
                        bs: &mut p.bs,
                    };
                    let ratio = mature_step::<V>(&mut scratch, &mut slot, kappa, x, &mut nothing);
                    let u = ratio.1.ln();
                    as_doubles(&mut slot)[3 * d] += u;
                    u
                }
            };
            us.push(u);
        }
        (slot, us)
    }

    /// `w` in registers and in memory is the same arithmetic, bit for bit; the zeros above each
    /// column's diagonal (and below row d) stay exactly zero frame after frame.
    #[test]
    fn registers_and_memory_agree_and_padding_stays_zero() {
        let d = 50;
        let (a, ua) = mature_after::<simd::Portable>(d, 40, false);
        let (b, ub) = mature_after::<simd::Portable>(d, 40, true);
        assert_eq!(
            ua.iter().map(|u| u.to_bits()).collect::<Vec<_>>(),
            ub.iter().map(|u| u.to_bits()).collect::<Vec<_>>()
        );
        let model = NiwModel::new(NiwPrior::default_for(d).unwrap());
        let p = PerRun::new(d, 0.1, model.cholesky_prior());
        assert!(a == b, "registers and memory differ");
        for (k, &first) in p.columns.iter().enumerate() {
            let chunks = d.div_ceil(LANES) - k / LANES;
            let col = &a[first..first + chunks];
            for (i, v) in col.iter().flat_map(|l| l.0).enumerate() {
                let row = k / LANES * LANES + i;
                if row < k || row >= d {
                    assert_eq!(v.to_bits(), 0, "column {k}, row {row}");
                }
            }
        }
    }

    /// Every instruction set this CPU runs gives the same per-run statistics: AVX-512 and AVX2
    /// bit for bit, the portable vectors to rounding.
    #[test]
    fn every_instruction_set_agrees_per_run() {
        let d = 20;
        let best = detect_simd();
        let (p_slot, p_u) = mature_after::<simd::Portable>(d, 30, false);
        #[cfg(target_arch = "x86_64")]
        {
            let mut fused = Vec::new();
            if best == Simd::Avx512 {
                fused.push(mature_after::<simd::Avx512>(d, 30, false));
            }
            if best != Simd::Portable {
                fused.push(mature_after::<simd::Avx2>(d, 30, false));
            }
            for (slot, u) in &fused {
                for (a, b) in u.iter().zip(&p_u) {
                    assert!((a - b).abs() <= 1e-12 * a.abs().max(1.0));
                }
                for (a, b) in slot.iter().zip(&p_slot) {
                    for (x, y) in a.0.iter().zip(b.0) {
                        assert!((x - y).abs() <= 1e-9 * x.abs().max(1.0));
                    }
                }
            }
            if let [a, b] = &fused[..] {
                assert_eq!(a, b);
            }
        }
        let _ = (best, p_slot);
    }
}
