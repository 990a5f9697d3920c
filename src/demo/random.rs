//! Random streams: every room, view and frame draws from its own ChaCha8
//! stream keyed by the seed and its purpose, so the images depend neither
//! on the number of threads nor on the order of drawing.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A ChaCha8 stream for one purpose: FNV-1a over the seed and the tags, so
/// every room, view and frame has its own stream and adding a room changes
/// no other room.
pub(super) fn stream(seed: u64, tags: &[&str]) -> ChaCha8Rng {
    const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut h = FNV_OFFSET;
    let mut eat = |b: u8| {
        h ^= u64::from(b);
        h = h.wrapping_mul(FNV_PRIME);
    };
    seed.to_le_bytes().into_iter().for_each(&mut eat);
    for t in tags {
        t.bytes().for_each(&mut eat);
        eat(0xff);
    }
    ChaCha8Rng::seed_from_u64(h)
}

pub(super) fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f32, f32)) -> f32 {
    lo + (hi - lo) * rng.random::<f32>()
}

pub(super) fn chance(rng: &mut ChaCha8Rng, p: f32) -> bool {
    rng.random::<f32>() < p
}

/// Unit-variance, zero-mean noise, nearly Gaussian: the Irwin-Hall sum of
/// four 16-bit uniforms from one draw. Sensor noise for 230 000 pixels a
/// view; a third of the cost of an exact normal sample.
pub(super) fn gaussish(rng: &mut ChaCha8Rng) -> f32 {
    // Four uniforms on [0, 1) sum to mean 2, variance 4/12.
    const SCALE: f32 = 1.732_050_8 / 65_536.0; // sqrt(3) / 2^16
    let r: u64 = rng.random();
    let sum = (r & 0xffff) + ((r >> 16) & 0xffff) + ((r >> 32) & 0xffff) + (r >> 48);
    (sum as f32 - 2.0 * 65_536.0) * SCALE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_by_tag_and_seed() {
        let draw = |seed, tag: &str| stream(seed, &[tag]).random::<u64>();
        assert_eq!(draw(1, "a"), draw(1, "a"));
        assert_ne!(draw(1, "a"), draw(1, "b"));
        assert_ne!(draw(1, "a"), draw(2, "a"));
        // Tags are separated: ["ab", "c"] is not ["a", "bc"].
        assert_ne!(
            stream(1, &["ab", "c"]).random::<u64>(),
            stream(1, &["a", "bc"]).random::<u64>()
        );
    }
}
