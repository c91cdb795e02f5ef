//! The one matrix product of vigil-nn, with its rounding fixed by its definition.
//!
//! Every element is `dst[i, j] = fma(a[i, k-1], b[k-1, j], … fma(a[i, 0], b[0, j], start))`,
//! one fused multiply-add after another in increasing `p`, from `start` = 0 (or the old
//! `dst[i, j]` when accumulating). The kernels vectorise across `j` (and tile across `i`), never
//! across `p`, so each lane runs that same sequence: the bits do not depend on the vector width,
//! the tile shape, cache sizes or the thread count, and the portable kernel, the AVX2 kernel and
//! the AVX-512 kernel give identical results. (A BLAS-style `gemm` splits `p` into
//! cache-sized blocks and sums lanes in a width-dependent order; that is why training once
//! diverged between AVX2 and AVX-512 machines.)
//!
//! The products are small (13 → 64 → 64 → 6 policies), so the kernels are hand-written: they
//! pack `b` into panels of `NR` columns and `a` into blocks of `MR` rows, then run an
//! `MR × NR` register tile over `p`.

use std::cell::RefCell;
use std::sync::OnceLock;

use crate::NnError;

/// A read-only strided matrix view: element `(r, c)` is `data[r * rs + c * cs]`.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl<'a> View<'a> {
    /// Row-major `rows × cols`.
    pub fn rows(data: &'a [f32], cols: usize) -> Self {
        View { data, rs: cols, cs: 1 }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    pub fn transposed(data: &'a [f32], cols: usize) -> Self {
        View { data, rs: 1, cs: cols }
    }

    fn fits(&self, rows: usize, cols: usize) -> bool {
        rows == 0 || cols == 0 || (rows - 1) * self.rs + (cols - 1) * self.cs < self.data.len()
    }

    #[cfg(test)]
    fn at(&self, r: usize, c: usize) -> f32 {
        self.data[r * self.rs + c * self.cs]
    }
}

/// The instruction set the matrix kernels use. Every level computes the same bits (see the
/// module docs); the levels differ only in speed, so capping the level is a way to test that.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum KernelLevel {
    /// Plain Rust for the target's baseline (SSE2 on x86-64, NEON on aarch64). On x86-64 each
    /// fused multiply-add is a call to the C library's `fmaf`, so this level is slow there; it
    /// exists for CPUs without FMA and to check the others against.
    Portable,
    /// x86-64 with AVX2 and FMA (Haswell, Zen and later).
    Avx2,
    /// x86-64 with AVX-512F (and AVX2 + FMA, which its narrow products use).
    Avx512,
}

/// The environment variable that caps the kernel level: `portable`, `avx2` or `avx512`.
pub const KERNEL_ENV: &str = "VIGIL_KERNEL";

impl KernelLevel {
    /// Every level, lowest first.
    pub const ALL: [KernelLevel; 3] =
        [KernelLevel::Portable, KernelLevel::Avx2, KernelLevel::Avx512];

    /// The name [`KERNEL_ENV`] takes.
    pub fn name(self) -> &'static str {
        match self {
            KernelLevel::Portable => "portable",
            KernelLevel::Avx2 => "avx2",
            KernelLevel::Avx512 => "avx512",
        }
    }

    /// Whether this CPU can run the level's kernels.
    pub fn is_supported(self) -> bool {
        match self {
            KernelLevel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            KernelLevel::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            KernelLevel::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f") && KernelLevel::Avx2.is_supported()
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The levels this CPU can run, lowest first.
    pub fn supported() -> Vec<KernelLevel> {
        KernelLevel::ALL.into_iter().filter(|l| l.is_supported()).collect()
    }

    /// The level the kernels run at: the highest this CPU runs, or the one [`KERNEL_ENV`]
    /// names. An error for a name that is not a level or a level this
    /// CPU cannot run (the kernels then use the default; the CLI reports the error and stops).
    pub fn active() -> Result<KernelLevel, NnError> {
        static ACTIVE: OnceLock<Result<KernelLevel, String>> = OnceLock::new();
        ACTIVE.get_or_init(choose_level).clone().map_err(NnError::Parameter)
    }
}

/// The level used when [`KERNEL_ENV`] is not set: the highest this CPU runs (the levels differ
/// only in speed).
fn default_level() -> KernelLevel {
    KernelLevel::supported().pop().unwrap_or(KernelLevel::Portable)
}

fn choose_level() -> Result<KernelLevel, String> {
    let Some(value) = std::env::var_os(KERNEL_ENV) else { return Ok(default_level()) };
    let names = KernelLevel::ALL.map(KernelLevel::name).join(", ");
    let value = value.to_string_lossy();
    let Some(level) = KernelLevel::ALL.into_iter().find(|l| l.name() == value.trim()) else {
        return Err(format!(
            "{KERNEL_ENV}={} is not a kernel level; expected one of {names}",
            crate::text::excerpt(&value)
        ));
    };
    if !level.is_supported() {
        let supported = KernelLevel::supported().iter().map(|l| l.name()).collect::<Vec<_>>();
        return Err(format!(
            "{KERNEL_ENV}={}: this CPU cannot run that level; it supports {}",
            level.name(),
            supported.join(", ")
        ));
    }
    Ok(level)
}

fn level() -> KernelLevel {
    static LEVEL: OnceLock<KernelLevel> = OnceLock::new();
    *LEVEL.get_or_init(|| KernelLevel::active().unwrap_or_else(|_| default_level()))
}

/// `dst (m × n, row-major) = a (m × k) · b (k × n)`, or `dst += a · b` when `accumulate`, in
/// the order the module docs define. One thread: vigil parallelises above single products.
pub(crate) fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    accumulate: bool,
    a: View,
    b: View,
) {
    assert!(dst.len() >= m * n && a.fits(m, k) && b.fits(k, n), "matmul operands out of bounds");
    if m == 0 || n == 0 {
        return;
    }
    let product = Product { m, n, k, accumulate, a, b };
    PACKS.with_borrow_mut(|packs| match level() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `level` returns Avx512 only where the CPU has AVX-512F.
        KernelLevel::Avx512 => unsafe { avx512(&product, dst, packs) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `level` returns Avx2 only where the CPU has AVX2 and FMA.
        KernelLevel::Avx2 => unsafe { avx2(&product, dst, packs) },
        _ => portable(&product, dst, packs),
    });
}

/// One call's operands.
struct Product<'a> {
    m: usize,
    n: usize,
    k: usize,
    accumulate: bool,
    a: View<'a>,
    b: View<'a>,
}

impl Product<'_> {
    /// One or two rows of `a` against a transposed `b` (a forward pass of one input): packing
    /// would cost as much as the product, so each output is a dot product of two contiguous
    /// rows instead.
    fn is_dots(&self) -> bool {
        self.m <= 2 && self.a.cs == 1 && self.b.rs == 1
    }

    /// Products with one column (a value head, which fills one lane of eight of a column
    /// tile) or with few rows (acting batches of 16 states, where packing `b` — a layer's
    /// weights — costs as much as the product): these run [`row_vectorised`] instead, which
    /// vectorises across the rows of `a` and reads `b` where it is. (For the six logits of a
    /// large batch, a column tile reading `a` in place is faster than packing `a` for this.)
    fn is_row_vectorised(&self) -> bool {
        !self.is_dots() && self.m >= ROW_LANES && (self.n == 1 || self.m <= 4 * ROW_LANES)
    }
}

/// Packing buffers, one pair per thread, kept between calls (allocating per product cost more
/// than the small products themselves in earlier measurements).
#[derive(Default)]
struct Packs {
    a: Vec<f32>,
    b: Vec<f32>,
}

thread_local! {
    static PACKS: RefCell<Packs> = RefCell::default();
}

// Tiles per level: MR rows × NR columns of accumulators in registers (AVX2: 12 of 16 ymm;
// AVX-512: 12 of 32 zmm), and a narrow tile for products with few columns (the 6 logits). The
// tile changes the speed only, never the bits.

fn portable(p: &Product, dst: &mut [f32], packs: &mut Packs) {
    if p.is_dots() {
        dots(p, dst)
    } else if p.is_row_vectorised() {
        row_vectorised::<PortableRows>(p, dst, packs)
    } else {
        tiled::<4, 4, true>(p, dst, packs, fma_tile, fma_tile_in_place)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn avx2(p: &Product, dst: &mut [f32], packs: &mut Packs) {
    if p.is_dots() {
        dots(p, dst)
    } else if p.is_row_vectorised() {
        row_vectorised::<Avx2Rows>(p, dst, packs)
    } else if p.n <= 8 {
        // SAFETY (both): `avx2` runs only where the CPU has AVX2 and FMA.
        tiled::<12, 8, true>(p, dst, packs, fma_tile, |a, b, acc| unsafe {
            fma_tile_in_place_avx2(a, b, acc)
        })
    } else {
        tiled::<6, 16, true>(p, dst, packs, fma_tile, |a, b, acc| unsafe {
            fma_tile_in_place_avx2(a, b, acc)
        })
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn avx512(p: &Product, dst: &mut [f32], packs: &mut Packs) {
    if p.is_dots() || p.is_row_vectorised() || p.n <= 8 {
        // Narrow products gain nothing from 16 lanes, and compiled here the same loops ran
        // 10× slower (see `fma_tile_avx512`); the row-vectorised tile is written out with
        // AVX2 intrinsics.
        avx2(p, dst, packs)
    } else if p.n <= 16 {
        // SAFETY (both): this function runs only where the CPU has AVX-512F.
        let tile =
            |a: &[f32], b: &[f32], acc: &mut [[f32; 16]; 12]| unsafe { fma_tile_avx512(a, b, acc) };
        tiled::<12, 16, false>(p, dst, packs, tile, fma_tile_in_place)
    } else {
        let tile =
            |a: &[f32], b: &[f32], acc: &mut [[f32; 32]; 6]| unsafe { fma_tile_avx512(a, b, acc) };
        tiled::<6, 32, false>(p, dst, packs, tile, fma_tile_in_place)
    }
}

/// The product as dot products of `a`'s rows with `b`'s columns (both contiguous, see
/// [`Product::is_dots`]), eight columns at a time so that eight independent chains of
/// multiply-adds keep the FMA units busy.
#[inline(always)]
fn dots(p: &Product, dst: &mut [f32]) {
    const LANES: usize = 8;
    let Product { m, n, k, accumulate, a, b } = *p;
    let column = |j: usize| &b.data[j * b.cs..j * b.cs + k];
    for i in 0..m {
        let a_row = &a.data[i * a.rs..i * a.rs + k];
        let out = &mut dst[i * n..(i + 1) * n];
        for (chunk, out) in out.chunks_mut(LANES).enumerate() {
            let j0 = chunk * LANES;
            // Past column n, repeat the last column (its sums are computed and dropped).
            let columns: [&[f32]; LANES] = std::array::from_fn(|c| column((j0 + c).min(n - 1)));
            let mut acc = [0.0f32; LANES];
            if accumulate {
                acc[..out.len()].copy_from_slice(out);
            }
            for (q, &av) in a_row.iter().enumerate() {
                for (s, col) in acc.iter_mut().zip(&columns) {
                    // SAFETY: every column holds k values and q < k (bounds checks here cost
                    // more than the multiply-adds).
                    *s = av.mul_add(unsafe { *col.get_unchecked(q) }, *s);
                }
            }
            let len = out.len();
            out.copy_from_slice(&acc[..len]);
        }
    }
}

/// The product by `MR × NR` tiles. Inlined into each level's function so that the same code is
/// compiled with that level's instructions.
///
/// With `IN_PLACE`, `a` is read where it is (a batch of inputs, the deltas of the backward
/// pass or their transpose), one broadcast per row and `p`, instead of being packed: packing
/// it cost as much as a quarter of the multiply-adds of the 512-row products.
#[inline(always)]
fn tiled<const MR: usize, const NR: usize, const IN_PLACE: bool>(
    p: &Product,
    dst: &mut [f32],
    packs: &mut Packs,
    tile: impl Fn(&[f32], &[f32], &mut [[f32; NR]; MR]),
    tile_in_place: impl Fn(&InPlaceRows<MR>, &[f32], &mut [[f32; NR]; MR]),
) {
    let Product { m, n, k, accumulate, a, b } = *p;
    let panels = n.div_ceil(NR);
    pack_b::<NR>(b, k, n, &mut packs.b);
    let in_place = IN_PLACE && k > 0;
    if !in_place && packs.a.len() < k * MR {
        packs.a.resize(k * MR, 0.0);
    }
    let packed_a = &mut packs.a[..if in_place { 0 } else { k * MR }];
    for i0 in (0..m).step_by(MR) {
        let rows = MR.min(m - i0);
        // In place: where each row of this block starts (past the last row, the last row
        // again; those sums are computed and dropped).
        let a_rows = InPlaceRows {
            data: a.data,
            starts: std::array::from_fn(|r| (i0 + r.min(rows - 1)) * a.rs),
            step: a.cs,
        };
        if !in_place {
            pack_a::<MR>(a, i0, rows, k, packed_a);
        }
        for panel in 0..panels {
            let j0 = panel * NR;
            let cols = NR.min(n - j0);
            let mut acc = [[0.0f32; NR]; MR];
            if accumulate {
                for (r, acc_row) in acc.iter_mut().enumerate().take(rows) {
                    copy_prefix::<NR>(acc_row, &dst[(i0 + r) * n + j0..], cols);
                }
            }
            let packed_b = &packs.b[panel * k * NR..(panel + 1) * k * NR];
            if in_place {
                tile_in_place(&a_rows, packed_b, &mut acc);
            } else {
                tile(packed_a, packed_b, &mut acc);
            }
            for (r, acc_row) in acc.iter().enumerate().take(rows) {
                copy_prefix::<NR>(&mut dst[(i0 + r) * n + j0..], acc_row, cols);
            }
        }
    }
}

/// `b` as panels of `NR` columns, `p`-major inside a panel (row `p` of a panel is `NR`
/// contiguous values), zero-padded past column `n`. Reads along whichever axis is contiguous.
/// `acc[r][c] = fma(a_p[r], b_p[c], acc[r][c])` for each `p` in turn, over `MR`-value groups of
/// the packed `a` and `NR`-value rows of the packed `b`.
#[inline(always)]
fn fma_tile<const MR: usize, const NR: usize>(a: &[f32], b: &[f32], acc: &mut [[f32; NR]; MR]) {
    for (group, b_row) in a.chunks_exact(MR).zip(b.chunks_exact(NR)) {
        for (acc_row, &av) in acc.iter_mut().zip(group) {
            for (c, &bv) in acc_row.iter_mut().zip(b_row) {
                *c = av.mul_add(bv, *c);
            }
        }
    }
}

/// `MR` rows of `a` where they are: element `p` of row `r` is `data[starts[r] + p · step]`.
struct InPlaceRows<'a, const MR: usize> {
    data: &'a [f32],
    starts: [usize; MR],
    step: usize,
}

impl<const MR: usize> InPlaceRows<'_, MR> {
    /// Whether every row holds `k` elements (what the tiles check before reading unchecked).
    fn holds(&self, k: usize) -> bool {
        k == 0 || self.starts.iter().all(|s| s + (k - 1) * self.step < self.data.len())
    }
}

/// [`fma_tile`] reading `a` in place: `acc[r][c] = fma(a[r, p], b_p[c], acc[r][c])` for each
/// `p` in turn (`b` holds `k` rows of `NR`).
#[inline(always)]
fn fma_tile_in_place<const MR: usize, const NR: usize>(
    rows: &InPlaceRows<MR>,
    b: &[f32],
    acc: &mut [[f32; NR]; MR],
) {
    let k = b.len() / NR;
    assert!(rows.holds(k), "in-place tile: rows out of bounds");
    for (q, b_row) in b.chunks_exact(NR).enumerate() {
        for (acc_row, start) in acc.iter_mut().zip(&rows.starts) {
            let av = rows.data[start + q * rows.step];
            for (c, &bv) in acc_row.iter_mut().zip(b_row) {
                *c = av.mul_add(bv, *c);
            }
        }
    }
}

/// [`fma_tile_in_place`] for `NR` = 8 or 16 in AVX2 registers, written out: left to the
/// compiler, the tile stayed in memory and was updated one scalar multiply-add at a time.
/// Each lane's fused multiply-adds are the same, in the same order, so the bits are too.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_tile_in_place_avx2<const MR: usize, const NR: usize>(
    rows: &InPlaceRows<MR>,
    b: &[f32],
    acc: &mut [[f32; NR]; MR],
) {
    use std::arch::x86_64::{__m256, _mm256_broadcast_ss, _mm256_fmadd_ps, _mm256_loadu_ps};
    use std::arch::x86_64::{_mm256_setzero_ps, _mm256_storeu_ps};
    const { assert!(NR == 8 || NR == 16) };
    let vectors = NR / 8;
    let k = b.len() / NR;
    assert!(rows.holds(k), "in-place tile: rows out of bounds");
    let mut regs: [[__m256; 2]; MR] = [[_mm256_setzero_ps(); 2]; MR];
    for (reg, row) in regs.iter_mut().zip(acc.iter()) {
        for (v, r) in reg.iter_mut().enumerate().take(vectors) {
            // SAFETY: row has NR ≥ 8(v + 1) values.
            *r = unsafe { _mm256_loadu_ps(row.as_ptr().add(8 * v)) };
        }
    }
    // SAFETY: every start is in bounds (`holds`).
    let ptrs: [*const f32; MR] =
        std::array::from_fn(|r| unsafe { rows.data.as_ptr().add(rows.starts[r]) });
    let step = rows.step;
    for (q, b_row) in b.chunks_exact(NR).enumerate() {
        // SAFETY: b_row has NR values.
        let b0 = unsafe { _mm256_loadu_ps(b_row.as_ptr()) };
        let b1 = if vectors == 2 { unsafe { _mm256_loadu_ps(b_row.as_ptr().add(8)) } } else { b0 };
        for (reg, ptr) in regs.iter_mut().zip(&ptrs) {
            // SAFETY: start + q · step is in bounds for q < k, checked above.
            let a = unsafe { _mm256_broadcast_ss(&*ptr.add(q * step)) };
            reg[0] = _mm256_fmadd_ps(a, b0, reg[0]);
            if vectors == 2 {
                reg[1] = _mm256_fmadd_ps(a, b1, reg[1]);
            }
        }
    }
    for (reg, row) in regs.iter().zip(acc.iter_mut()) {
        for (v, r) in reg.iter().enumerate().take(vectors) {
            // SAFETY: as above.
            unsafe { _mm256_storeu_ps(row.as_mut_ptr().add(8 * v), *r) };
        }
    }
}

/// [`fma_tile`] for `NR` = 16 or 32 in AVX-512 registers, written out: left to the compiler
/// with AVX-512 enabled, the same loop kept the tile in memory and updated it column by column
/// with gathers and scatters, 8–14× slower than AVX2. Each lane's fused multiply-adds are the
/// same, in the same order, so the bits are too.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_tile_avx512<const MR: usize, const NR: usize>(
    a: &[f32],
    b: &[f32],
    acc: &mut [[f32; NR]; MR],
) {
    use std::arch::x86_64::{__m512, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps};
    use std::arch::x86_64::{_mm512_setzero_ps, _mm512_storeu_ps};
    const { assert!(NR == 16 || NR == 32) };
    let vectors = NR / 16;
    let mut regs: [[__m512; 2]; MR] = [[_mm512_setzero_ps(); 2]; MR];
    for (reg, row) in regs.iter_mut().zip(acc.iter()) {
        for (v, r) in reg.iter_mut().enumerate().take(vectors) {
            // SAFETY: row has NR ≥ 16(v + 1) values.
            *r = unsafe { _mm512_loadu_ps(row.as_ptr().add(16 * v)) };
        }
    }
    for (group, b_row) in a.chunks_exact(MR).zip(b.chunks_exact(NR)) {
        // SAFETY: b_row has NR values.
        let b0 = unsafe { _mm512_loadu_ps(b_row.as_ptr()) };
        let b1 = if vectors == 2 { unsafe { _mm512_loadu_ps(b_row.as_ptr().add(16)) } } else { b0 };
        for (reg, &av) in regs.iter_mut().zip(group) {
            let a = _mm512_set1_ps(av);
            reg[0] = _mm512_fmadd_ps(a, b0, reg[0]);
            if vectors == 2 {
                reg[1] = _mm512_fmadd_ps(a, b1, reg[1]);
            }
        }
    }
    for (reg, row) in regs.iter().zip(acc.iter_mut()) {
        for (v, r) in reg.iter().enumerate().take(vectors) {
            // SAFETY: as above.
            unsafe { _mm512_storeu_ps(row.as_mut_ptr().add(16 * v), *r) };
        }
    }
}

/// The lanes of one vector of the row-vectorised tile ([`row_vectorised`]): eight f32 (AVX2).
const ROW_LANES: usize = 8;

/// `MV` vectors of [`ROW_LANES`] rows by `NJ` columns of accumulators.
type RowAcc<const MV: usize, const NJ: usize> = [[[f32; ROW_LANES]; MV]; NJ];

/// A row-vectorised register tile at one kernel level: `acc[j][v][l]` (row `8v + l` of the
/// block, column `j0 + j`) becomes `fma(a_p[8v + l], b[p, j0 + j], acc[j][v][l])` for each
/// `p` in turn — the same sequence per element as every other kernel.
trait RowTile {
    /// [`pack_a`], or a faster equivalent at this level.
    fn pack<const MR: usize>(a: View, i0: usize, rows: usize, k: usize, out: &mut [f32]) {
        pack_a::<MR>(a, i0, rows, k, out)
    }

    /// `a`: `k` groups of `8·MV` packed rows; `b` read in place from column `j0`.
    fn tile<const MV: usize, const NJ: usize>(
        a: &[f32],
        b: View,
        j0: usize,
        k: usize,
        acc: &mut RowAcc<MV, NJ>,
    );
}

/// [`RowTile`] in plain Rust (`mul_add`).
struct PortableRows;

impl RowTile for PortableRows {
    #[inline(always)]
    fn tile<const MV: usize, const NJ: usize>(
        a: &[f32],
        b: View,
        j0: usize,
        k: usize,
        acc: &mut RowAcc<MV, NJ>,
    ) {
        for (q, group) in a.chunks_exact(ROW_LANES * MV).take(k).enumerate() {
            for (jj, acc_col) in acc.iter_mut().enumerate() {
                let bv = b.data[q * b.rs + (j0 + jj) * b.cs];
                for (acc_v, lanes) in acc_col.iter_mut().zip(group.chunks_exact(ROW_LANES)) {
                    for (c, &av) in acc_v.iter_mut().zip(lanes) {
                        *c = av.mul_add(bv, *c);
                    }
                }
            }
        }
    }
}

/// [`RowTile`] in AVX2 registers, written out with intrinsics (one load per row vector, one
/// broadcast of `b[p, j]` per column, `MV · NJ` fused multiply-adds per `p`).
#[cfg(target_arch = "x86_64")]
struct Avx2Rows;

#[cfg(target_arch = "x86_64")]
impl RowTile for Avx2Rows {
    #[inline(always)]
    fn pack<const MR: usize>(a: View, i0: usize, rows: usize, k: usize, out: &mut [f32]) {
        if a.cs == 1 {
            // SAFETY: this impl runs only from `avx2` (the CPU has AVX2).
            unsafe { pack_rows_avx2::<MR>(a, i0, rows, k, out) }
        } else {
            pack_a::<MR>(a, i0, rows, k, out)
        }
    }

    #[inline(always)]
    fn tile<const MV: usize, const NJ: usize>(
        a: &[f32],
        b: View,
        j0: usize,
        k: usize,
        acc: &mut RowAcc<MV, NJ>,
    ) {
        assert!(a.len() >= k * ROW_LANES * MV, "row tile: packed rows out of bounds");
        let last = (k.max(1) - 1) * b.rs + (j0 + NJ - 1) * b.cs;
        assert!(k == 0 || last < b.data.len(), "row tile: b out of bounds");
        // SAFETY: this impl runs only from `avx2` (the CPU has AVX2 and FMA); the bounds are
        // checked above.
        unsafe { row_tile_avx2::<MV, NJ>(a, b, j0, k, acc) }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn row_tile_avx2<const MV: usize, const NJ: usize>(
    a: &[f32],
    b: View,
    j0: usize,
    k: usize,
    acc: &mut RowAcc<MV, NJ>,
) {
    use std::arch::x86_64::{__m256, _mm256_broadcast_ss, _mm256_fmadd_ps, _mm256_loadu_ps};
    use std::arch::x86_64::{_mm256_setzero_ps, _mm256_storeu_ps};
    let mut regs: [[__m256; MV]; NJ] = [[_mm256_setzero_ps(); MV]; NJ];
    for (reg_col, acc_col) in regs.iter_mut().zip(acc.iter()) {
        for (r, lanes) in reg_col.iter_mut().zip(acc_col) {
            // SAFETY: `lanes` holds 8 values.
            *r = unsafe { _mm256_loadu_ps(lanes.as_ptr()) };
        }
    }
    let (ap, bp) = (a.as_ptr(), b.data.as_ptr());
    for q in 0..k {
        let mut av = [_mm256_setzero_ps(); MV];
        for (v, x) in av.iter_mut().enumerate() {
            // SAFETY: the caller checked a.len() ≥ k · 8 · MV.
            *x = unsafe { _mm256_loadu_ps(ap.add((q * MV + v) * ROW_LANES)) };
        }
        for (jj, reg_col) in regs.iter_mut().enumerate() {
            // SAFETY: the caller checked the last index of b read here.
            let bv = unsafe { _mm256_broadcast_ss(&*bp.add(q * b.rs + (j0 + jj) * b.cs)) };
            for (r, x) in reg_col.iter_mut().zip(&av) {
                *r = _mm256_fmadd_ps(*x, bv, *r);
            }
        }
    }
    for (reg_col, acc_col) in regs.iter().zip(acc.iter_mut()) {
        for (r, lanes) in reg_col.iter().zip(acc_col) {
            // SAFETY: as above.
            unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), *r) };
        }
    }
}

/// [`pack_a`] for an `a` with contiguous rows (`a.cs == 1`, a batch of inputs), by 8 × 8
/// transposes in AVX2 registers: element by element, the packing cost more than the
/// multiply-adds of the products it serves. Moves values only, so the bits cannot change.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pack_rows_avx2<const MR: usize>(
    a: View,
    i0: usize,
    rows: usize,
    k: usize,
    out: &mut [f32],
) {
    use std::arch::x86_64::{__m256, _mm256_loadu_ps, _mm256_permute2f128_ps};
    use std::arch::x86_64::{_mm256_shuffle_ps, _mm256_storeu_ps};
    use std::arch::x86_64::{_mm256_unpackhi_ps, _mm256_unpacklo_ps};
    const { assert!(MR.is_multiple_of(8)) };
    assert!(a.cs == 1 && out.len() >= k * MR && a.fits(i0 + rows, k), "pack: out of bounds");
    let full = k / 8 * 8;
    for r0 in (0..MR).step_by(8) {
        let block = rows.saturating_sub(r0).min(8);
        let row = |r: usize| (i0 + r0 + r) * a.rs;
        let mut q_done = 0;
        if block == 8 {
            for q0 in (0..full).step_by(8) {
                // SAFETY: rows i0 + r0 .. + 8 are below i0 + rows and q0 + 8 ≤ k (`fits`).
                let v: [__m256; 8] = std::array::from_fn(|r| unsafe {
                    _mm256_loadu_ps(a.data.as_ptr().add(row(r) + q0))
                });
                let t0 = _mm256_unpacklo_ps(v[0], v[1]);
                let t1 = _mm256_unpackhi_ps(v[0], v[1]);
                let t2 = _mm256_unpacklo_ps(v[2], v[3]);
                let t3 = _mm256_unpackhi_ps(v[2], v[3]);
                let t4 = _mm256_unpacklo_ps(v[4], v[5]);
                let t5 = _mm256_unpackhi_ps(v[4], v[5]);
                let t6 = _mm256_unpacklo_ps(v[6], v[7]);
                let t7 = _mm256_unpackhi_ps(v[6], v[7]);
                let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                let columns = [
                    _mm256_permute2f128_ps::<0x20>(u0, u4),
                    _mm256_permute2f128_ps::<0x20>(u1, u5),
                    _mm256_permute2f128_ps::<0x20>(u2, u6),
                    _mm256_permute2f128_ps::<0x20>(u3, u7),
                    _mm256_permute2f128_ps::<0x31>(u0, u4),
                    _mm256_permute2f128_ps::<0x31>(u1, u5),
                    _mm256_permute2f128_ps::<0x31>(u2, u6),
                    _mm256_permute2f128_ps::<0x31>(u3, u7),
                ];
                for (c, column) in columns.iter().enumerate() {
                    // SAFETY: (q0 + c) · MR + r0 + 8 ≤ k · MR ≤ out.len().
                    unsafe { _mm256_storeu_ps(out.as_mut_ptr().add((q0 + c) * MR + r0), *column) };
                }
            }
            q_done = full;
        }
        for q in q_done..k {
            let group = &mut out[q * MR + r0..q * MR + r0 + 8];
            for (r, g) in group.iter_mut().enumerate() {
                *g = if r < block { a.data[row(r) + q] } else { 0.0 };
            }
        }
    }
}

/// The product vectorised across the rows of `a` ([`Product::is_row_vectorised`]): blocks of
/// `8·MV` rows of `a` are packed (`k` groups of `8·MV` values), `b` is read where it is, one
/// value per column and `p` broadcast to every lane. Inlined into each level's function.
#[inline(always)]
fn row_vectorised<T: RowTile>(p: &Product, dst: &mut [f32], packs: &mut Packs) {
    if p.n == 1 {
        // One column (a value head): eight vectors of rows keep eight chains of
        // multiply-adds in flight.
        rows_by::<T, 64, 8, 1>(p, dst, packs)
    } else {
        rows_by::<T, 16, 2, 6>(p, dst, packs)
    }
}

/// [`row_vectorised`] with blocks of `MR = 8·MV` rows and column groups of `NJ` (a last, narrower group
/// takes the remaining columns).
#[inline(always)]
fn rows_by<T: RowTile, const MR: usize, const MV: usize, const NJ: usize>(
    p: &Product,
    dst: &mut [f32],
    packs: &mut Packs,
) {
    const { assert!(MR == ROW_LANES * MV && NJ <= 6) };
    let Product { m, n, k, a, .. } = *p;
    if packs.a.len() < k * MR {
        packs.a.resize(k * MR, 0.0);
    }
    let packed_a = &mut packs.a[..k * MR];
    for i0 in (0..m).step_by(MR) {
        let rows = MR.min(m - i0);
        T::pack::<MR>(a, i0, rows, k, packed_a);
        let mut j0 = 0;
        while j0 + NJ <= n {
            row_group::<T, MV, NJ>(p, dst, packed_a, i0, rows, j0);
            j0 += NJ;
        }
        match n - j0 {
            0 => {}
            1 => row_group::<T, MV, 1>(p, dst, packed_a, i0, rows, j0),
            2 => row_group::<T, MV, 2>(p, dst, packed_a, i0, rows, j0),
            3 => row_group::<T, MV, 3>(p, dst, packed_a, i0, rows, j0),
            4 => row_group::<T, MV, 4>(p, dst, packed_a, i0, rows, j0),
            _ => row_group::<T, MV, 5>(p, dst, packed_a, i0, rows, j0),
        }
    }
}

/// One `rows × NJ` block of `dst` at `(i0, j0)` through the row tile: loaded (when
/// accumulating) and stored element by element, as the tile holds it transposed.
#[inline(always)]
fn row_group<T: RowTile, const MV: usize, const NJ: usize>(
    p: &Product,
    dst: &mut [f32],
    packed_a: &[f32],
    i0: usize,
    rows: usize,
    j0: usize,
) {
    let n = p.n;
    let mut acc: RowAcc<MV, NJ> = [[[0.0; ROW_LANES]; MV]; NJ];
    if p.accumulate {
        for (jj, acc_col) in acc.iter_mut().enumerate() {
            for r in 0..rows {
                acc_col[r / ROW_LANES][r % ROW_LANES] = dst[(i0 + r) * n + j0 + jj];
            }
        }
    }
    T::tile::<MV, NJ>(packed_a, p.b, j0, p.k, &mut acc);
    for (jj, acc_col) in acc.iter().enumerate() {
        for r in 0..rows {
            dst[(i0 + r) * n + j0 + jj] = acc_col[r / ROW_LANES][r % ROW_LANES];
        }
    }
}

#[inline(always)]
fn pack_b<const NR: usize>(b: View, k: usize, n: usize, out: &mut Vec<f32>) {
    let panels = n.div_ceil(NR);
    // Grown, never shrunk: the buffer serves every shape, and shrinking it made the next
    // larger product zero-fill it again (every value used is written below).
    if out.len() < panels * k * NR {
        out.resize(panels * k * NR, 0.0);
    }
    for (panel, packed) in out[..panels * k * NR].chunks_exact_mut((k * NR).max(1)).enumerate() {
        let j0 = panel * NR;
        let cols = NR.min(n - j0);
        if b.cs == 1 {
            for (q, row) in packed.chunks_exact_mut(NR).enumerate() {
                copy_prefix::<NR>(row, &b.data[q * b.rs + j0..], cols);
                zero_from(row, cols);
            }
        } else {
            for jj in 0..cols {
                let column = b.data[(j0 + jj) * b.cs..].iter().step_by(b.rs);
                for (row, &v) in packed.chunks_exact_mut(NR).zip(column) {
                    row[jj] = v;
                }
            }
            packed.chunks_exact_mut(NR).for_each(|row| zero_from(row, cols));
        }
    }
}

/// Rows `i0 .. i0 + rows` of `a` as `k` groups of `MR` values (group `p` holds column `p`),
/// zero-padded past the last row. Reads along whichever axis is contiguous.
#[inline(always)]
fn pack_a<const MR: usize>(a: View, i0: usize, rows: usize, k: usize, out: &mut [f32]) {
    if a.rs == 1 {
        for (q, group) in out.chunks_exact_mut(MR).enumerate() {
            copy_prefix::<MR>(group, &a.data[i0 + q * a.cs..], rows);
            zero_from(group, rows);
        }
    } else {
        for r in 0..rows {
            let row = a.data[(i0 + r) * a.rs..].iter().step_by(a.cs).take(k);
            for (group, &v) in out.chunks_exact_mut(MR).zip(row) {
                group[r] = v;
            }
        }
        out.chunks_exact_mut(MR).for_each(|group| zero_from(group, rows));
    }
}

/// `dst[..len] = src[..len]` where `len` is usually the whole of `dst` (a full tile): that
/// case has a length known at compile time and becomes a few vector moves, where a general
/// `copy_from_slice` is a `memmove` call that cost more than the small copies themselves.
#[inline(always)]
fn copy_prefix<const N: usize>(dst: &mut [f32], src: &[f32], len: usize) {
    if len == N && dst.len() >= N {
        dst[..N].copy_from_slice(&src[..N]);
    } else {
        dst[..len].iter_mut().zip(&src[..len]).for_each(|(d, s)| *d = *s);
    }
}

/// Zeroes `row[from..]` (the padding past a partial tile), element by element.
#[inline(always)]
fn zero_from(row: &mut [f32], from: usize) {
    row.iter_mut().skip(from).for_each(|v| *v = 0.0);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition, one element at a time.
    fn reference(m: usize, n: usize, k: usize, dst: &mut [f32], acc: bool, a: View, b: View) {
        for i in 0..m {
            for j in 0..n {
                let mut s = if acc { dst[i * n + j] } else { 0.0 };
                for q in 0..k {
                    s = a.at(i, q).mul_add(b.at(q, j), s);
                }
                dst[i * n + j] = s;
            }
        }
    }

    fn values(len: usize, seed: u64) -> Vec<f32> {
        let bits = |i: usize| crate::rng::split_mix64(seed.wrapping_mul(1 << 32) + i as u64);
        (0..len).map(|i| (bits(i) >> 40) as f32 / (1u64 << 23) as f32 - 1.0).collect()
    }

    #[test]
    fn every_supported_level_computes_the_definition_bit_for_bit() {
        let shapes = [
            (1, 6, 64),
            (1, 64, 13),
            (2, 13, 9),
            (7, 6, 64),
            (13, 64, 64),
            (64, 13, 100),
            (33, 17, 0),
            (5, 40, 3),
            (1, 3, 0),
            // The row-vectorised tile: acting batches, the heads, partial blocks and groups.
            (16, 64, 13),
            (16, 6, 64),
            (16, 64, 64),
            (70, 1, 64),
            (37, 7, 20),
            (9, 1, 5),
            (8, 13, 0),
            (33, 40, 3),
            (24, 5, 16),
            (64, 1, 13),
            (17, 64, 9),
        ];
        for (case, &(m, n, k)) in shapes.iter().enumerate() {
            for layout in 0..4 {
                let (a_transposed, b_transposed) = (layout & 1 == 1, layout & 2 == 2);
                let a_data = values(m * k, 2 * case as u64 + 1);
                let b_data = values(k * n, 2 * case as u64 + 2);
                let a = if a_transposed {
                    View::transposed(&a_data, m)
                } else {
                    View::rows(&a_data, k)
                };
                let b = if b_transposed {
                    View::transposed(&b_data, k)
                } else {
                    View::rows(&b_data, n)
                };
                for accumulate in [false, true] {
                    let start = values(m * n, 99 + case as u64);
                    let mut want = start.clone();
                    reference(m, n, k, &mut want, accumulate, a, b);
                    let product = Product { m, n, k, accumulate, a, b };
                    for level in KernelLevel::supported() {
                        let mut got = start.clone();
                        let mut packs = Packs::default();
                        match level {
                            KernelLevel::Portable => portable(&product, &mut got, &mut packs),
                            #[cfg(target_arch = "x86_64")]
                            // SAFETY: `supported` lists only levels this CPU runs.
                            KernelLevel::Avx2 => unsafe { avx2(&product, &mut got, &mut packs) },
                            #[cfg(target_arch = "x86_64")]
                            // SAFETY: as above.
                            KernelLevel::Avx512 => unsafe {
                                avx512(&product, &mut got, &mut packs)
                            },
                            #[cfg(not(target_arch = "x86_64"))]
                            _ => unreachable!(),
                        }
                        let same = got.iter().zip(&want).all(|(x, y)| x.to_bits() == y.to_bits());
                        assert!(
                            same,
                            "{level:?} {m}×{n}×{k} layout {layout} accumulate {accumulate}"
                        );
                    }
                }
            }
        }
    }
}
