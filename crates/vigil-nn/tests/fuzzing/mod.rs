//! What the fuzz tests of every parser share: mutations of valid seeds driven by
//! proptest (bit flips, truncations, splices, insertions, numbers replaced by huge or
//! non-finite ones), and a global allocator that bounds memory — any single allocation above
//! [`LIMIT`] aborts the test binary (the allocation fails), and [`check_case`] fails the case
//! whose live memory grew by more than [`LIMIT`].
//!
//! Included by path from the fuzz tests of several crates, so it has no crate-specific code.
#![allow(dead_code)]

use proptest::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Most memory one parse may take, in one allocation or in all that are live at once.
pub const LIMIT: usize = 256 << 20;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

/// Counts live bytes and refuses single allocations above [`LIMIT`].
pub struct Bounded;

unsafe impl GlobalAlloc for Bounded {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > LIMIT {
            return std::ptr::null_mut(); // handle_alloc_error: the binary aborts, the test fails
        }
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let live = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(live, Ordering::Relaxed);
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > LIMIT {
            return std::ptr::null_mut();
        }
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            let live = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(live, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > LIMIT {
            return std::ptr::null_mut();
        }
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
            let live = LIVE.fetch_add(new_size, Ordering::Relaxed) + new_size;
            PEAK.fetch_max(live, Ordering::Relaxed);
        }
        p
    }
}

/// One fuzz test at a time in a binary, so that the peak measured is that test's own.
pub static SERIAL: Mutex<()> = Mutex::new(());

/// Runs one case and fails it if live memory grew by more than [`LIMIT`] meanwhile.
pub fn check_case<T>(f: impl FnOnce() -> T) -> Result<T, TestCaseError> {
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let out = f();
    let grew = PEAK.load(Ordering::Relaxed).saturating_sub(before);
    prop_assert!(grew <= LIMIT, "a parse took {grew} bytes at once");
    Ok(out)
}

/// Cases per parser: a few thousand, each test well under 20 s in release. The stream of
/// cases is fixed, so CI runs the same cases every time and a failure reproduces; set
/// `PROPTEST_RNG_SEED` to explore others.
pub fn config(cases: u32) -> ProptestConfig {
    let seed = std::env::var("PROPTEST_RNG_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(2026);
    ProptestConfig {
        cases,
        failure_persistence: None,
        rng_seed: proptest::test_runner::RngSeed::Fixed(seed),
        ..ProptestConfig::default()
    }
}

/// Numbers that break naive parsers: huge, non-finite, overflowing, negative zero.
pub const HOSTILE_NUMBERS: &[&str] = &[
    "1e999",
    "-1e999",
    "3.4e38",
    "-3e38",
    "3e38",
    "1.7976931348623157e308",
    "18446744073709551615",
    "10000000000000000000",
    "1000000000",
    "100000",
    "1048577",
    "4294967296",
    "-1",
    "-0",
    "0",
    "nan",
    "inf",
    "1e-400",
    "0x10",
    "99999999999999999999999999999999999999999999",
];

/// Byte patterns for binary formats: huge varints, NaN/∞ floats, maximal integers.
pub const HOSTILE_BYTES: &[&[u8]] = &[
    &[0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01],
    &[0xff, 0xff, 0xff, 0xff, 0x0f],
    &[0x80, 0x80, 0x80, 0x80, 0x04],
    &[0x00, 0x00, 0xc0, 0x7f], // f32 NaN
    &[0x00, 0x00, 0x80, 0x7f], // f32 +inf
    &[0xff, 0xff, 0xff, 0xff],
    &[0x00],
];

#[derive(Clone, Debug)]
pub enum Mutation {
    Flip {
        at: usize,
        bit: u8,
    },
    Truncate {
        at: usize,
    },
    /// Copies `len` bytes from `from` over `to` (a splice of the input with itself).
    Splice {
        from: usize,
        to: usize,
        len: usize,
    },
    /// Repeats `len` bytes at `at` (grows lists, duplicates tables and keys).
    Duplicate {
        at: usize,
        len: usize,
    },
    Insert {
        at: usize,
        bytes: Vec<u8>,
    },
    /// Replaces the `nth` number of a text (a run of digits) by a hostile number.
    Number {
        nth: usize,
        with: usize,
    },
    /// Overwrites bytes at `at` with a hostile byte pattern.
    Pattern {
        at: usize,
        with: usize,
    },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        any::<usize>().prop_map(|at| Mutation::Truncate { at }),
        (any::<usize>(), any::<usize>(), 1usize..64).prop_map(|(from, to, len)| Mutation::Splice {
            from,
            to,
            len
        }),
        (any::<usize>(), 1usize..256).prop_map(|(at, len)| Mutation::Duplicate { at, len }),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        (any::<usize>(), any::<usize>()).prop_map(|(nth, with)| Mutation::Number { nth, with }),
        (any::<usize>(), any::<usize>()).prop_map(|(at, with)| Mutation::Pattern { at, with }),
    ]
}

/// A seed index and 1–5 mutations.
pub fn mutated(seeds: usize) -> impl Strategy<Value = (usize, Vec<Mutation>)> {
    (0..seeds, prop::collection::vec(mutation(), 1..6))
}

/// Applies `mutations` to `seed`.
pub fn apply(seed: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for m in mutations {
        let n = b.len().max(1);
        match m {
            Mutation::Flip { at, bit } => {
                if !b.is_empty() {
                    let i = at % b.len();
                    b[i] ^= 1 << bit;
                }
            }
            Mutation::Truncate { at } => b.truncate(at % n),
            Mutation::Splice { from, to, len } => {
                if !b.is_empty() {
                    let (from, to) = (from % b.len(), to % b.len());
                    let len = (*len).min(b.len() - from).min(b.len() - to);
                    let chunk = b[from..from + len].to_vec();
                    b[to..to + len].copy_from_slice(&chunk);
                }
            }
            Mutation::Duplicate { at, len } => {
                if !b.is_empty() {
                    let at = at % b.len();
                    let len = (*len).min(b.len() - at);
                    let chunk = b[at..at + len].to_vec();
                    b.splice(at..at, chunk);
                }
            }
            Mutation::Insert { at, bytes } => {
                let at = at % (b.len() + 1);
                b.splice(at..at, bytes.iter().copied());
            }
            Mutation::Number { nth, with } => {
                let runs: Vec<(usize, usize)> = digit_runs(&b);
                if !runs.is_empty() {
                    let (s, e) = runs[nth % runs.len()];
                    let number = HOSTILE_NUMBERS[with % HOSTILE_NUMBERS.len()].as_bytes();
                    b.splice(s..e, number.iter().copied());
                }
            }
            Mutation::Pattern { at, with } => {
                let p = HOSTILE_BYTES[with % HOSTILE_BYTES.len()];
                let at = at % (b.len() + 1);
                let end = (at + p.len()).min(b.len());
                b.splice(at..end, p.iter().copied());
            }
        }
    }
    b
}

/// Byte ranges of the maximal runs of ASCII digits (with a `.`, `e` or sign inside).
fn digit_runs(b: &[u8]) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let s = i;
            while i < b.len() && (b[i].is_ascii_digit() || matches!(b[i], b'.' | b'e' | b'E')) {
                i += 1;
            }
            runs.push((s, i));
        } else {
            i += 1;
        }
    }
    runs
}
