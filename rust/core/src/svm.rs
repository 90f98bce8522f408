//! Linear SVM by dual coordinate descent (Hsieh et al. 2008, as in liblinear), for goal
//! detection on ST-HMP features (001 §3.4): squared-hinge loss, one-vs-rest for more than two
//! classes, dense or CSR input. Only the weight vector and the dual variables are kept, never a
//! Gram matrix of the (very wide) features.

use crate::error::{Error, Result, check_finite};
use crate::rng::SplitMix64;

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Training rows, dense (row-major) or compressed sparse rows.
#[derive(Debug, Clone, Copy)]
pub enum Rows<'a> {
    Dense {
        data: &'a [f64],
        rows: usize,
        cols: usize,
    },
    /// Column indices as `u32` (scipy's int32 indices reinterpret as they are, without a
    /// copy: the training matrices of goal detection hold tens of millions of entries).
    Csr {
        data: &'a [f64],
        indices: &'a [u32],
        indptr: &'a [usize],
        rows: usize,
        cols: usize,
    },
}

impl<'a> Rows<'a> {
    pub fn rows(&self) -> usize {
        match self {
            Rows::Dense { rows, .. } | Rows::Csr { rows, .. } => *rows,
        }
    }
    pub fn cols(&self) -> usize {
        match self {
            Rows::Dense { cols, .. } | Rows::Csr { cols, .. } => *cols,
        }
    }

    /// Checks the rows (shape, CSR structure, column range, finite values) and returns each
    /// row's squared norm, which the solver needs: one pass over the entries for both, on two
    /// threads for large matrices (each over half the entries; the first bad entry in row
    /// order is the one reported, as on one thread).
    fn checked_norms(&self) -> Result<Vec<f64>> {
        match *self {
            Rows::Dense { data, rows, cols } => {
                if rows == 0 || cols == 0 {
                    return Err(Error::Empty {
                        name: "X".into(),
                        what: "the training set".into(),
                    });
                }
                if data.len() != rows * cols {
                    return Err(Error::shape("X", format!("{rows} x {cols}"), data.len()));
                }
                check_finite("X", data, cols, 0)?;
                Ok(data
                    .chunks(cols)
                    .map(|r| r.iter().map(|v| v * v).sum())
                    .collect())
            }
            Rows::Csr {
                data,
                indices,
                indptr,
                rows,
                cols,
            } => {
                if rows == 0 || cols == 0 {
                    return Err(Error::Empty {
                        name: "X".into(),
                        what: "the training set".into(),
                    });
                }
                if indptr.len() != rows + 1
                    || indptr[0] != 0
                    || indptr[rows] != data.len()
                    || indices.len() != data.len()
                    || indptr.windows(2).any(|w| w[0] > w[1])
                {
                    return Err(Error::shape(
                        "X",
                        "a valid CSR matrix (indptr of rows + 1 increasing offsets)",
                        "inconsistent indptr / indices / data",
                    ));
                }
                let scan = |first: usize, last: usize| -> Result<Vec<f64>> {
                    (first..last)
                        .map(|i| csr_row_norm(data, indices, indptr, cols, i))
                        .collect()
                };
                let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
                if cores < 2 || data.len() < PARALLEL_CHECK_MIN_ENTRIES {
                    return scan(0, rows);
                }
                let mid = indptr.partition_point(|&o| o < data.len() / 2).min(rows);
                let (low, high) = std::thread::scope(|scope| {
                    let high = scope.spawn(|| scan(mid, rows));
                    (scan(0, mid), high.join())
                });
                let mut norms = low?;
                norms.extend(high.unwrap_or_else(|panic| std::panic::resume_unwind(panic))?);
                Ok(norms)
            }
        }
    }

    fn validate(&self) -> Result<()> {
        self.checked_norms().map(|_| ())
    }

    /// `w . x_i` (without the bias).
    #[inline]
    fn dot(&self, i: usize, w: &[f64]) -> f64 {
        match *self {
            Rows::Dense { data, cols, .. } => dense_dot(&data[i * cols..(i + 1) * cols], w),
            Rows::Csr {
                data,
                indices,
                indptr,
                ..
            } => {
                let (lo, hi) = (indptr[i], indptr[i + 1]);
                sparse_dot(&data[lo..hi], &indices[lo..hi], 0, w)
            }
        }
    }

    /// Row `i`'s entries in one half of the columns: `(values, columns)` for CSR (columns
    /// relative to the half's first), or the dense slice.
    #[inline]
    fn half(&self, i: usize, half: Half, halves: &Halves) -> RowPart<'a> {
        match *self {
            Rows::Dense { data, cols, .. } => {
                let row = &data[i * cols..(i + 1) * cols];
                let (lo, hi) = row.split_at(halves.split);
                RowPart::Dense(if half == Half::Low { lo } else { hi })
            }
            Rows::Csr {
                data,
                indices,
                indptr,
                ..
            } => {
                let (lo, mid, hi) = (indptr[i], halves.mid[i], indptr[i + 1]);
                let (range, offset) = match half {
                    Half::Low => (lo..mid, 0),
                    Half::High => (mid..hi, halves.split as u32),
                };
                RowPart::Sparse(&data[range.clone()], &indices[range], offset)
            }
        }
    }
}

/// Matrices with at least this many entries are checked and scored on two threads (the goal
/// detectors' hold ~15 million: a pass over them costs ~20 ms, a tenth of a fit).
const PARALLEL_CHECK_MIN_ENTRIES: usize = 1 << 20;

/// Row `i`'s squared norm, or the first entry of it with a column out of range or a value
/// that is not finite.
fn csr_row_norm(
    data: &[f64],
    indices: &[u32],
    indptr: &[usize],
    cols: usize,
    i: usize,
) -> Result<f64> {
    let (lo, hi) = (indptr[i], indptr[i + 1]);
    let (values, columns) = (&data[lo..hi], &indices[lo..hi]);
    // Four running sums (one would chain every add on the one before) and a branch-free check,
    // so the pass runs at the speed of memory.
    let (mut acc, mut bad) = ([0.0; 4], false);
    for (v, c) in values.chunks_exact(4).zip(columns.chunks_exact(4)) {
        for k in 0..4 {
            acc[k] += v[k] * v[k];
            bad |= (c[k] as usize >= cols) | !v[k].is_finite();
        }
    }
    let tail = values.len() - values.len() % 4;
    let mut rest = 0.0;
    for (&v, &c) in values[tail..].iter().zip(&columns[tail..]) {
        rest += v * v;
        bad |= (c as usize >= cols) | !v.is_finite();
    }
    let sum = (acc[0] + acc[1]) + (acc[2] + acc[3]) + rest;
    if !bad {
        return Ok(sum);
    }
    let p = lo
        + (lo..hi)
            .position(|p| indices[p] as usize >= cols || !data[p].is_finite())
            .unwrap_or(0);
    let j = indices[p];
    if j as usize >= cols {
        // scipy's int32 indices arrive reinterpreted: a negative one reads as 2^31 or more
        let found = if j > i32::MAX as u32 && cols <= i32::MAX as usize {
            format!("a negative column index ({}) in row {i}", j as i32)
        } else {
            format!("{j} in row {i}")
        };
        return Err(Error::shape(
            "X",
            format!("column indices below {cols}"),
            found,
        ));
    }
    Err(Error::NonFinite {
        name: "X".into(),
        row: i,
        col: j as usize,
        value: data[p],
    })
}

/// Entries ahead of the current one whose weight is prefetched: a row's columns are sorted
/// but ~10 apart, so nearly every entry touches a new cache line of `w`, and the hardware
/// prefetcher does not follow indexed loads.
const PREFETCH_AHEAD: usize = 64;

#[inline(always)]
fn prefetch(w: &[f64], cols: &[u32], offset: u32, at: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(&c) = cols.get(at) {
        // SAFETY: a prefetch is a hint and never faults; the address lies inside `w` anyway
        // (indices were validated against the column count).
        unsafe {
            use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
            _mm_prefetch::<_MM_HINT_T0>(w.as_ptr().wrapping_add((c - offset) as usize).cast());
        }
    }
}

fn dense_dot(x: &[f64], w: &[f64]) -> f64 {
    x.iter().zip(w).map(|(a, b)| a * b).sum()
}

/// `w . x` over sparse entries whose columns, less `offset`, index `w`.
fn sparse_dot(values: &[f64], cols: &[u32], offset: u32, w: &[f64]) -> f64 {
    // Four running sums: one would chain every add on the one before (a row has ~17,000
    // entries in the goal detectors' features).
    let mut acc = [0.0; 4];
    let mut chunks = values.chunks_exact(4).zip(cols.chunks_exact(4));
    for (j, (v, c)) in (&mut chunks).enumerate() {
        prefetch(w, cols, offset, 4 * j + PREFETCH_AHEAD);
        for k in 0..4 {
            acc[k] += v[k] * w[(c[k] - offset) as usize];
        }
    }
    let tail = values.len() - values.len() % 4;
    let rest: f64 = values[tail..]
        .iter()
        .zip(&cols[tail..])
        .map(|(v, &c)| v * w[(c - offset) as usize])
        .sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + rest
}

/// Which half of the columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Half {
    Low,
    High,
}

/// The split of every row into two column halves. The solver computes `w . x_i` as the low
/// half's dot plus the high half's, in that order, whether one thread or two run it, so a fit
/// gives the same weights on any machine.
struct Halves {
    split: usize,
    /// CSR: per row, the first entry at or past `split`.
    mid: Vec<usize>,
}

impl Halves {
    fn of(x: &Rows<'_>) -> Self {
        let split = x.cols() / 2;
        let mid = match *x {
            Rows::Dense { .. } => Vec::new(),
            Rows::Csr {
                indices, indptr, ..
            } => (0..x.rows())
                .map(|i| {
                    let (lo, hi) = (indptr[i], indptr[i + 1]);
                    lo + indices[lo..hi].partition_point(|&c| (c as usize) < split)
                })
                .collect(),
        };
        Self { split, mid }
    }
}

/// One row's entries in one half of the columns.
#[derive(Clone, Copy)]
enum RowPart<'a> {
    Dense(&'a [f64]),
    Sparse(&'a [f64], &'a [u32], u32),
}

impl RowPart<'_> {
    #[inline]
    fn dot(self, w: &[f64]) -> f64 {
        match self {
            RowPart::Dense(x) => dense_dot(x, w),
            RowPart::Sparse(v, c, offset) => sparse_dot(v, c, offset, w),
        }
    }

    /// `w += scale * x`.
    #[inline]
    fn axpy(self, scale: f64, w: &mut [f64]) {
        match self {
            RowPart::Dense(x) => {
                for (wv, xv) in w.iter_mut().zip(x) {
                    *wv += scale * xv;
                }
            }
            RowPart::Sparse(values, cols, offset) => {
                for (j, (v, &c)) in values.iter().zip(cols).enumerate() {
                    if j % 4 == 0 {
                        prefetch(w, cols, offset, j + PREFETCH_AHEAD);
                    }
                    w[(c - offset) as usize] += scale * v;
                }
            }
        }
    }
}

/// Options of [`LinearSvm::fit`]; the defaults are scikit-learn's `LinearSVC`'s.
#[derive(Debug, Clone, PartialEq)]
pub struct SvmOptions {
    pub c: f64,
    pub tol: f64,
    pub max_iter: usize,
    pub seed: u64,
    /// The constant feature appended for the intercept (liblinear's bias; 0 for none).
    pub bias: f64,
}

impl Default for SvmOptions {
    fn default() -> Self {
        Self {
            c: 1.0,
            tol: 1e-4,
            max_iter: 1000,
            seed: 0,
            bias: 1.0,
        }
    }
}

/// A fitted linear SVM: one weight vector (and intercept) per class, or one for two classes.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearSvm {
    pub classes: Vec<i64>,
    /// Row-major `models x cols`.
    pub weights: Vec<f64>,
    pub intercepts: Vec<f64>,
    /// Epochs the solver ran, per model.
    pub iterations: Vec<usize>,
    cols: usize,
}

/// Rows with at least this many entries on average are solved on two threads, one per column
/// half (the goal detectors' rows hold ~17,000): below it, handing each row's dot product across
/// would cost more than it saves.
const PARALLEL_MIN_ROW_ENTRIES: usize = 2048;

/// The dual variables and the coordinate step of dual coordinate descent for the
/// squared-hinge SVM with labels y in {-1, +1}.
struct Dual<'a> {
    y: &'a [f64],
    qii: Vec<f64>,
    alpha: Vec<f64>,
    diag: f64,
    bias: f64,
    b: f64,
    pg_max: f64,
    pg_min: f64,
}

impl<'a> Dual<'a> {
    /// `norms`: each row's squared norm.
    fn new(norms: &[f64], y: &'a [f64], opt: &SvmOptions) -> Self {
        let diag = 0.5 / opt.c;
        Self {
            y,
            qii: norms
                .iter()
                .map(|n| n + opt.bias * opt.bias + diag)
                .collect(),
            alpha: vec![0.0; norms.len()],
            diag,
            bias: opt.bias,
            b: 0.0,
            pg_max: f64::NEG_INFINITY,
            pg_min: f64::INFINITY,
        }
    }

    fn start_epoch(&mut self) {
        (self.pg_max, self.pg_min) = (f64::NEG_INFINITY, f64::INFINITY);
    }

    /// Optimises row i's dual variable given `w . x_i`; returns the step `delta` to add times
    /// `x_i` to `w` (exactly 0: nothing to add).
    fn step(&mut self, i: usize, dot: f64) -> f64 {
        let (y, alpha) = (self.y[i], self.alpha[i]);
        let g = y * (dot + self.b * self.bias) - 1.0 + self.diag * alpha;
        let pg = if alpha == 0.0 { g.min(0.0) } else { g };
        self.pg_max = self.pg_max.max(pg);
        self.pg_min = self.pg_min.min(pg);
        if pg.abs() <= 1e-12 {
            return 0.0;
        }
        self.alpha[i] = (alpha - g / self.qii[i]).max(0.0);
        let delta = (self.alpha[i] - alpha) * y;
        self.b += delta * self.bias;
        delta
    }

    fn converged(&self, tol: f64) -> bool {
        self.pg_max - self.pg_min <= tol
    }
}

/// Each epoch visits the rows in a fresh seeded order; both threads draw the same orders.
fn shuffle(order: &mut [usize], rng: &mut SplitMix64) {
    for i in (1..order.len()).rev() {
        order.swap(i, rng.below(i + 1));
    }
}

/// Dual coordinate descent for the squared-hinge SVM with labels y in {-1, +1}.
fn solve(x: &Rows<'_>, norms: &[f64], y: &[f64], opt: &SvmOptions) -> (Vec<f64>, f64, usize) {
    let halves = Halves::of(x);
    let mut descent = Descent::new(x, norms, y, opt, &halves);
    let (Rows::Dense { data, .. } | Rows::Csr { data, .. }) = *x;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cores >= 2 && data.len() / x.rows() >= PARALLEL_MIN_ROW_ENTRIES {
        descent.epochs_on_two_threads();
    }
    while !descent.finished() {
        descent.serial_epoch();
    }
    (descent.w, descent.dual.b * opt.bias, descent.epochs)
}

/// When the threads spend more than this share of two epochs in a row (after the first, which
/// also pages `w` in) waiting for each other (another process holds the second core), the
/// remaining epochs run on one thread: the arithmetic is the same either way, so the switch
/// does not change the result.
const MAX_WAITING_SHARE: f64 = 0.25;

/// The state of a fit between epochs, so that epochs on two threads and on one can follow
/// each other.
struct Descent<'a> {
    x: &'a Rows<'a>,
    halves: &'a Halves,
    opt: &'a SvmOptions,
    w: Vec<f64>,
    dual: Dual<'a>,
    order: Vec<usize>,
    rng: SplitMix64,
    epochs: usize,
    converged: bool,
}

impl<'a> Descent<'a> {
    fn new(
        x: &'a Rows<'a>,
        norms: &[f64],
        y: &'a [f64],
        opt: &'a SvmOptions,
        halves: &'a Halves,
    ) -> Self {
        Self {
            x,
            halves,
            opt,
            w: vec![0.0; x.cols()],
            dual: Dual::new(norms, y, opt),
            order: (0..x.rows()).collect(),
            rng: SplitMix64::new(opt.seed),
            epochs: 0,
            converged: false,
        }
    }

    fn finished(&self) -> bool {
        self.converged || self.epochs >= self.opt.max_iter
    }

    fn serial_epoch(&mut self) {
        let (x, halves) = (self.x, self.halves);
        self.epochs += 1;
        shuffle(&mut self.order, &mut self.rng);
        self.dual.start_epoch();
        let (w_lo, w_hi) = self.w.split_at_mut(halves.split);
        for &i in &self.order {
            let (lo, hi) = (x.half(i, Half::Low, halves), x.half(i, Half::High, halves));
            let delta = self.dual.step(i, lo.dot(w_lo) + hi.dot(w_hi));
            if delta != 0.0 {
                lo.axpy(delta, w_lo);
                hi.axpy(delta, w_hi);
            }
        }
        self.converged = self.dual.converged(self.opt.tol);
    }

    /// Epochs as [`Descent::serial_epoch`] runs them, with the high column half's dot products
    /// and updates on a second thread: each thread owns its half of `w`, and the two meet once
    /// per row to add the halves' dots. Returns when finished or when waiting costs more than
    /// [`MAX_WAITING_SHARE`] of two epochs in a row.
    fn epochs_on_two_threads(&mut self) {
        let (x, halves, opt) = (self.x, self.halves, self.opt);
        let mailbox = Mailbox {
            partial: AtomicU64::new(0),
            partial_seq: AtomicUsize::new(0),
            delta: AtomicU64::new(0),
            delta_seq: AtomicUsize::new(0),
            epochs_open: AtomicUsize::new(0),
            abort: AtomicBool::new(false),
        };
        // The worker draws the same row orders from copies of the same generator.
        let (mut worker_order, mut worker_rng) = (self.order.clone(), self.rng.clone());
        let (w_lo, w_hi) = self.w.split_at_mut(halves.split);
        let (dual, order, rng) = (&mut self.dual, &mut self.order, &mut self.rng);
        let (epochs, converged) = (&mut self.epochs, &mut self.converged);
        std::thread::scope(|scope| {
            let mb = &mailbox;
            scope.spawn(move || {
                let _guard = AbortOnUnwind(mb);
                let mut done = 0;
                for epoch in 0.. {
                    if !mb.wait(|| mb.epochs_open.load(Ordering::Acquire) > epoch) {
                        return;
                    }
                    if mb.epochs_open.load(Ordering::Acquire) == STOP {
                        return;
                    }
                    shuffle(&mut worker_order, &mut worker_rng);
                    for &i in &worker_order {
                        let hi = x.half(i, Half::High, halves);
                        mb.partial.store(hi.dot(w_hi).to_bits(), Ordering::Relaxed);
                        done += 1;
                        mb.partial_seq.store(done, Ordering::Release);
                        if !mb.wait(|| mb.delta_seq.load(Ordering::Acquire) == done) {
                            return;
                        }
                        let delta = f64::from_bits(mb.delta.load(Ordering::Relaxed));
                        if delta != 0.0 {
                            hi.axpy(delta, w_hi);
                        }
                    }
                }
            });
            let _guard = AbortOnUnwind(mb);
            let (mut done, mut slow_epochs) = (0, 0);
            for epoch in 0.. {
                if *converged || *epochs >= opt.max_iter {
                    break;
                }
                mb.epochs_open.store(epoch + 1, Ordering::Release);
                *epochs += 1;
                shuffle(order, rng);
                dual.start_epoch();
                let started = Instant::now();
                let mut waiting = Duration::ZERO;
                for &i in order.iter() {
                    let lo = x.half(i, Half::Low, halves);
                    let dot_lo = lo.dot(w_lo);
                    done += 1;
                    let asked = Instant::now();
                    if !mb.wait(|| mb.partial_seq.load(Ordering::Acquire) == done) {
                        return;
                    }
                    waiting += asked.elapsed();
                    let dot_hi = f64::from_bits(mb.partial.load(Ordering::Relaxed));
                    let delta = dual.step(i, dot_lo + dot_hi);
                    mb.delta.store(delta.to_bits(), Ordering::Release);
                    mb.delta_seq.store(done, Ordering::Release);
                    if delta != 0.0 {
                        lo.axpy(delta, w_lo);
                    }
                }
                *converged = dual.converged(opt.tol);
                let slow =
                    waiting.as_secs_f64() > MAX_WAITING_SHARE * started.elapsed().as_secs_f64();
                slow_epochs = if slow && epoch > 0 {
                    slow_epochs + 1
                } else {
                    0
                };
                if slow_epochs == 2 {
                    break;
                }
            }
            mb.epochs_open.store(STOP, Ordering::Release);
        });
    }
}

/// What the two threads hand each other: per row, the high half's dot (worker to main) and the
/// step (main to worker), each published with the count of rows done so far.
struct Mailbox {
    partial: AtomicU64,
    partial_seq: AtomicUsize,
    delta: AtomicU64,
    delta_seq: AtomicUsize,
    /// The worker may start epoch e once this exceeds e; `STOP` ends it.
    epochs_open: AtomicUsize,
    /// Set when either side leaves early (a panic), so the other stops waiting.
    abort: AtomicBool,
}

const STOP: usize = usize::MAX;

impl Mailbox {
    /// Spins until `ready` holds (or the other side aborted: false).
    fn wait(&self, ready: impl Fn() -> bool) -> bool {
        let mut spins = 0u32;
        while !ready() {
            if self.abort.load(Ordering::Relaxed) {
                return false;
            }
            spins += 1;
            if spins < 2000 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
        true
    }
}

/// Sets `abort` when dropped during a panic.
struct AbortOnUnwind<'a>(&'a Mailbox);

impl Drop for AbortOnUnwind<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.abort.store(true, Ordering::Relaxed);
        }
    }
}

impl LinearSvm {
    pub fn fit(x: Rows<'_>, labels: &[i64], options: &SvmOptions) -> Result<Self> {
        let norms = x.checked_norms()?;
        if labels.len() != x.rows() {
            return Err(Error::shape(
                "y",
                format!("{} labels (one per row of X)", x.rows()),
                labels.len(),
            ));
        }
        if !(options.c.is_finite() && options.c > 0.0) {
            return Err(Error::invalid("C", options.c, "must be finite and > 0"));
        }
        let mut classes = labels.to_vec();
        classes.sort_unstable();
        classes.dedup();
        if classes.len() < 2 {
            return Err(Error::invalid(
                "y",
                format!("{classes:?}"),
                "needs at least two classes",
            ));
        }
        let positive: Vec<i64> = if classes.len() == 2 {
            vec![classes[1]]
        } else {
            classes.clone()
        };
        let mut weights = Vec::new();
        let mut intercepts = Vec::new();
        let mut iterations = Vec::new();
        for &c in &positive {
            let y: Vec<f64> = labels
                .iter()
                .map(|&l| if l == c { 1.0 } else { -1.0 })
                .collect();
            let (w, b, it) = solve(&x, &norms, &y, options);
            weights.extend(w);
            intercepts.push(b);
            iterations.push(it);
        }
        Ok(Self {
            classes,
            weights,
            intercepts,
            iterations,
            cols: x.cols(),
        })
    }

    /// Decision values, row-major `rows x models` (one column for two classes).
    pub fn decision_function(&self, x: Rows<'_>) -> Result<Vec<f64>> {
        x.validate()?;
        if x.cols() != self.cols {
            return Err(Error::shape(
                "X",
                format!("{} features, as in training", self.cols),
                x.cols(),
            ));
        }
        let models = self.intercepts.len();
        let scores = |first: usize, last: usize| -> Vec<f64> {
            let mut out = Vec::with_capacity((last - first) * models);
            for i in first..last {
                for m in 0..models {
                    out.push(
                        x.dot(i, &self.weights[m * self.cols..(m + 1) * self.cols])
                            + self.intercepts[m],
                    );
                }
            }
            out
        };
        let (Rows::Dense { data, .. } | Rows::Csr { data, .. }) = x;
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        if cores < 2 || data.len() * models < PARALLEL_CHECK_MIN_ENTRIES {
            return Ok(scores(0, x.rows()));
        }
        // Rows are independent: half of them on a second thread, the same values.
        let mid = x.rows() / 2;
        let (mut low, high) = std::thread::scope(|scope| {
            let high = scope.spawn(|| scores(mid, x.rows()));
            (scores(0, mid), high.join())
        });
        low.extend(high.unwrap_or_else(|panic| std::panic::resume_unwind(panic)));
        Ok(low)
    }

    pub fn predict(&self, x: Rows<'_>) -> Result<Vec<i64>> {
        let models = self.intercepts.len();
        let scores = self.decision_function(x)?;
        Ok(scores
            .chunks(models)
            .map(|s| {
                if models == 1 {
                    self.classes[usize::from(s[0] > 0.0)]
                } else {
                    let best = (0..models)
                        .max_by(|&a, &b| s[a].total_cmp(&s[b]))
                        .expect("at least one model");
                    self.classes[best]
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Large matrices are checked on two threads: the same norms as on one, and the first bad
    /// entry in row order reported whichever half it lies in.
    #[test]
    fn checks_on_two_threads_report_the_first_bad_entry_and_the_same_norms() {
        let mut rng = SplitMix64::new(3);
        let (rows, cols) = (1200, 1000);
        let mut data: Vec<f64> = (0..rows * cols).map(|_| rng.next_f64() - 0.5).collect();
        let mut indices: Vec<u32> = (0..rows * cols).map(|p| (p % cols) as u32).collect();
        let indptr: Vec<usize> = (0..=rows).map(|i| i * cols).collect();
        assert!(data.len() >= PARALLEL_CHECK_MIN_ENTRIES);
        let x = |data: &[f64], indices: &[u32]| {
            Rows::Csr {
                data,
                indices,
                indptr: &indptr,
                rows,
                cols,
            }
            .checked_norms()
        };
        let norms = x(&data, &indices).unwrap();
        let serial = Rows::Csr {
            data: &data[..10 * cols],
            indices: &indices[..10 * cols],
            indptr: &indptr[..11],
            rows: 10,
            cols,
        }
        .checked_norms()
        .unwrap();
        assert_eq!(serial, norms[..10], "one thread and two agree");
        for (i, n) in norms.iter().enumerate() {
            let plain: f64 = data[i * cols..(i + 1) * cols].iter().map(|v| v * v).sum();
            assert!((n - plain).abs() <= 1e-12 * plain, "row {i}");
        }
        indices[1000 * cols + 7] = u32::MAX; // -1 as scipy's int32
        data[900 * cols + 3] = f64::NAN;
        match x(&data, &indices) {
            Err(Error::NonFinite {
                row: 900, col: 3, ..
            }) => {}
            other => panic!("expected the NaN of row 900 first, got {other:?}"),
        }
        data[900 * cols + 3] = 0.5;
        let err = x(&data, &indices).unwrap_err().to_string();
        assert!(
            err.contains("negative column index (-1) in row 1000"),
            "{err}"
        );
    }

    /// Scores of a large matrix, half of its rows on a second thread, are the rows' own dots.
    #[test]
    fn scores_on_two_threads_are_each_rows_dot() {
        let mut rng = SplitMix64::new(8);
        let (rows, cols) = (700, 2000);
        let data: Vec<f64> = (0..rows * cols).map(|_| rng.next_f64() - 0.5).collect();
        let indices: Vec<u32> = (0..rows * cols).map(|p| (p % cols) as u32).collect();
        let indptr: Vec<usize> = (0..=rows).map(|i| i * cols).collect();
        let x = Rows::Csr {
            data: &data,
            indices: &indices,
            indptr: &indptr,
            rows,
            cols,
        };
        assert!(data.len() >= PARALLEL_CHECK_MIN_ENTRIES);
        let model = LinearSvm {
            classes: vec![0, 1, 2],
            weights: (0..3 * cols).map(|_| rng.next_f64()).collect(),
            intercepts: vec![0.1, -0.2, 0.3],
            iterations: vec![1; 3],
            cols,
        };
        let scores = model.decision_function(x).unwrap();
        for i in [0, 1, 349, 350, 699] {
            for m in 0..3 {
                let w = &model.weights[m * cols..(m + 1) * cols];
                let expected = x.dot(i, w) + model.intercepts[m];
                assert_eq!(
                    scores[i * 3 + m].to_bits(),
                    expected.to_bits(),
                    "row {i}, model {m}"
                );
            }
        }
    }

    /// The two-thread solver runs the serial solver's arithmetic: same weights to the bit, so a
    /// fit does not depend on the machine's core count.
    #[test]
    fn two_threads_give_the_serial_weights_exactly() {
        let mut rng = SplitMix64::new(5);
        let (n, d) = (60, 3000);
        let (mut data, mut indices, mut indptr, mut y) =
            (Vec::new(), Vec::new(), vec![0], Vec::new());
        for i in 0..n {
            for j in 0..d {
                if rng.next_f64() < 0.3 {
                    let shift = if i % 2 == 1 && j % 7 == 0 { 0.5 } else { 0.0 };
                    data.push(rng.next_f64() + shift);
                    indices.push(j as u32);
                }
            }
            indptr.push(data.len());
            y.push(if i % 2 == 1 { 1.0 } else { -1.0 });
        }
        let x = Rows::Csr {
            data: &data,
            indices: &indices,
            indptr: &indptr,
            rows: n,
            cols: d,
        };
        let halves = Halves::of(&x);
        let opt = SvmOptions::default();
        let norms = x.checked_norms().unwrap();
        let mut serial = Descent::new(&x, &norms, &y, &opt, &halves);
        while !serial.finished() {
            serial.serial_epoch();
        }
        // Two threads from the start, and two threads after two serial epochs.
        let mut threaded = Descent::new(&x, &norms, &y, &opt, &halves);
        threaded.epochs_on_two_threads();
        let mut mixed = Descent::new(&x, &norms, &y, &opt, &halves);
        mixed.serial_epoch();
        mixed.serial_epoch();
        mixed.epochs_on_two_threads();
        assert!(serial.epochs > 2);
        for other in [&mut threaded, &mut mixed] {
            // A loaded machine may hand epochs back to one thread; finish them there.
            while !other.finished() {
                other.serial_epoch();
            }
            assert_eq!(serial.epochs, other.epochs);
            assert_eq!(serial.dual.b.to_bits(), other.dual.b.to_bits());
            assert!(
                serial
                    .w
                    .iter()
                    .zip(&other.w)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
        }
    }

    #[test]
    fn separates_two_blobs_dense_and_sparse_alike() {
        let mut rng = SplitMix64::new(2);
        let (n, d) = (200, 5);
        let mut data = Vec::new();
        let mut y = Vec::new();
        for i in 0..n {
            let label = (i % 2) as i64;
            for j in 0..d {
                let centre = if label == 1 && j < 2 { 2.0 } else { 0.0 };
                data.push(centre + rng.next_f64() - 0.5);
            }
            y.push(label);
        }
        let dense = Rows::Dense {
            data: &data,
            rows: n,
            cols: d,
        };
        let svm = LinearSvm::fit(dense, &y, &SvmOptions::default()).unwrap();
        let acc = svm
            .predict(dense)
            .unwrap()
            .iter()
            .zip(&y)
            .filter(|(a, b)| a == b)
            .count();
        assert_eq!(acc, n);
        let indptr: Vec<usize> = (0..=n).map(|i| i * d).collect();
        let indices: Vec<u32> = (0..n * d).map(|p| (p % d) as u32).collect();
        let csr = Rows::Csr {
            data: &data,
            indices: &indices,
            indptr: &indptr,
            rows: n,
            cols: d,
        };
        let svm2 = LinearSvm::fit(csr, &y, &SvmOptions::default()).unwrap();
        for (a, b) in svm.weights.iter().zip(&svm2.weights) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(matches!(
            LinearSvm::fit(dense, &vec![0; n], &SvmOptions::default()),
            Err(Error::InvalidParameter { .. })
        ));
    }
}
