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
    } else {
        tiled::<4, 4>(p, dst, packs, fma_tile)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn avx2(p: &Product, dst: &mut [f32], packs: &mut Packs) {
    if p.is_dots() {
        dots(p, dst)
    } else if p.n <= 8 {
        tiled::<12, 8>(p, dst, packs, fma_tile)
    } else {
        tiled::<6, 16>(p, dst, packs, fma_tile)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn avx512(p: &Product, dst: &mut [f32], packs: &mut Packs) {
    if p.is_dots() || p.n <= 8 {
        // Narrow products gain nothing from 16 lanes, and compiled here the same loops ran
        // 10× slower (see `fma_tile_avx512`).
        avx2(p, dst, packs)
    } else if p.n <= 16 {
        // SAFETY (both): this function runs only where the CPU has AVX-512F.
        tiled::<12, 16>(p, dst, packs, |a, b, acc| unsafe { fma_tile_avx512(a, b, acc) })
    } else {
        tiled::<6, 32>(p, dst, packs, |a, b, acc| unsafe { fma_tile_avx512(a, b, acc) })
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
#[inline(always)]
fn tiled<const MR: usize, const NR: usize>(
    p: &Product,
    dst: &mut [f32],
    packs: &mut Packs,
    tile: impl Fn(&[f32], &[f32], &mut [[f32; NR]; MR]),
) {
    let Product { m, n, k, accumulate, a, b } = *p;
    let panels = n.div_ceil(NR);
    pack_b::<NR>(b, k, n, &mut packs.b);
    if packs.a.len() < k * MR {
        packs.a.resize(k * MR, 0.0);
    }
    let packed_a = &mut packs.a[..k * MR];
    for i0 in (0..m).step_by(MR) {
        let rows = MR.min(m - i0);
        pack_a::<MR>(a, i0, rows, k, packed_a);
        for panel in 0..panels {
            let j0 = panel * NR;
            let cols = NR.min(n - j0);
            let mut acc = [[0.0f32; NR]; MR];
            if accumulate {
                for (r, acc_row) in acc.iter_mut().enumerate().take(rows) {
                    copy_prefix::<NR>(acc_row, &dst[(i0 + r) * n + j0..], cols);
                }
            }
            tile(packed_a, &packs.b[panel * k * NR..(panel + 1) * k * NR], &mut acc);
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

#[inline(always)]
fn pack_b<const NR: usize>(b: View, k: usize, n: usize, out: &mut Vec<f32>) {
    let panels = n.div_ceil(NR);
    out.resize(panels * k * NR, 0.0);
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
