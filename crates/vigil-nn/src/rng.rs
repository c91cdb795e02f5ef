//! The two random-number helpers every vigil crate shares, in one place so that a seed
//! derivation or a uniform draw means the same bits everywhere (and results stay bit-identical
//! across crates that re-derive each other's seeds).
//!
//! ```
//! use vigil_nn::rng::{split_mix64, uniform01};
//! use rand_core::SeedableRng;
//! // Neighbouring inputs give unrelated outputs.
//! assert_ne!(split_mix64(0) >> 32, split_mix64(1) >> 32);
//! let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
//! let u = uniform01(&mut rng);
//! assert!((0.0..1.0).contains(&u));
//! ```

use rand_core::Rng;

/// The SplitMix64 increment (2^64 / φ, odd): what [`split_mix64`] adds before mixing, and the
/// usual multiplier for spreading small counters over all 64 bits.
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// The SplitMix64 finaliser alone (Stafford's "Mix13"): a bijection of `u64` in which every
/// input bit affects every output bit. [`split_mix64`] is this after adding [`GOLDEN_GAMMA`].
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One SplitMix64 output for state `z` (Steele, Lea & Flood 2014): `mix64(z + GOLDEN_GAMMA)`.
/// Used to derive seeds, so that neighbouring indices (environment 0, 1, …; episode 0, 1, …)
/// give unrelated seeds.
#[inline]
pub fn split_mix64(z: u64) -> u64 {
    mix64(z.wrapping_add(GOLDEN_GAMMA))
}

/// Uniform in [0, 1) from the top 53 bits of one `next_u64` (every representable multiple of
/// 2^-53 equally likely; 1.0 never comes out).
#[inline]
pub fn uniform01<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal draw by Box–Muller from two [`uniform01`] draws (the cosine branch only:
/// simple and deterministic per pair; initialisation and Gaussian exploration are not hot
/// paths).
#[inline]
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1 = 1.0 - uniform01(rng); // in (0, 1], so the log is finite
    let u2 = uniform01(rng);
    (-2.0 * libm::log(u1)).sqrt() * libm::cos(std::f64::consts::TAU * u2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_mix64_matches_the_reference_sequence() {
        // The first outputs of the reference SplitMix64 generator seeded with 0 (state advanced
        // by GOLDEN_GAMMA per call), as in Vigna's splitmix64.c.
        let mut state = 0u64;
        let mut next = || {
            let out = split_mix64(state);
            state = state.wrapping_add(GOLDEN_GAMMA);
            out
        };
        assert_eq!(next(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(next(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(next(), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn uniform01_maps_the_extreme_words_to_the_ends_of_the_interval() {
        struct Fixed(u64);
        impl rand_core::TryRng for Fixed {
            type Error = core::convert::Infallible;
            fn try_next_u32(&mut self) -> Result<u32, Self::Error> {
                Ok(self.0 as u32)
            }
            fn try_next_u64(&mut self) -> Result<u64, Self::Error> {
                Ok(self.0)
            }
            fn try_fill_bytes(&mut self, _: &mut [u8]) -> Result<(), Self::Error> {
                Ok(())
            }
        }
        assert_eq!(uniform01(&mut Fixed(0)), 0.0);
        assert_eq!(uniform01(&mut Fixed(u64::MAX)), 1.0 - 2f64.powi(-53));
        assert_eq!(uniform01(&mut Fixed(1 << 63)), 0.5);
    }
}
