//! Domain randomization of appearance: colours, transparency, floor and background patterns,
//! lights and camera roll, for the training distribution and a disjoint out-of-distribution
//! preset.
//!
//! The two presets never overlap: training colours have saturation <= 0.8 and value <= 0.85
//! and use the solid/checker/stripes/noise patterns; out-of-distribution colours are neon
//! (saturation and value >= 0.92) and use the rings/dots patterns, and the cameras roll up to
//! +-20 degrees (the paper's tilted monitor) instead of +-2.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::render::{Light, Pattern, Surface};

/// Which appearance distribution an episode is drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// The training distribution.
    Train,
    /// Palettes, patterns and camera roll never used in training.
    Ood,
}

/// The randomized look of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Appearance {
    /// Preset it was drawn from.
    pub preset: Preset,
    /// Floor (counting) or table (pouring) surface.
    pub floor: Surface,
    /// Walls.
    pub background: Surface,
    /// Light.
    pub light: Light,
    /// Clear colour beyond the walls.
    pub sky: [f32; 3],
    /// Camera roll of the episode, radians.
    pub roll: f32,
}

/// HSV (all in [0, 1]) to RGB.
#[expect(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    reason = "the hue sector h6 is in [0, 6): its truncation is the sector index 0..=5"
)]
pub fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h6 = (h.rem_euclid(1.0)) * 6.0;
    let c = v * s;
    let x = c * (1.0 - ((h6 % 2.0) - 1.0).abs());
    let (r, g, b) = match h6 as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

/// A random colour of the preset's palette.
pub fn color(rng: &mut ChaCha8Rng, preset: Preset) -> [f32; 3] {
    let h = rng.random::<f32>();
    match preset {
        Preset::Train => hsv(h, rng.random_range(0.15..0.8), rng.random_range(0.25..0.85)),
        Preset::Ood => hsv(h, rng.random_range(0.92..1.0), rng.random_range(0.92..1.0)),
    }
}

/// Relative luminance of a linear RGB colour.
pub fn luma(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// A random colour of the preset whose luminance differs from `other`'s by at least `min`
/// (after a few tries, the last draw), so that e.g. particles stay visible in their cup.
pub fn contrasting_color(
    rng: &mut ChaCha8Rng,
    preset: Preset,
    other: [f32; 3],
    min: f32,
) -> [f32; 3] {
    let mut c = color(rng, preset);
    for _ in 0..32 {
        if (luma(c) - luma(other)).abs() >= min {
            break;
        }
        c = color(rng, preset);
    }
    c
}

/// A random colour of the preset at least `min` (Euclidean RGB distance) from every colour of
/// `avoid` (after 64 tries, the draw farthest from them), so that e.g. objects stand out from
/// the floor they lie on.
pub fn distinct_color(
    rng: &mut ChaCha8Rng,
    preset: Preset,
    avoid: &[[f32; 3]],
    min: f32,
) -> [f32; 3] {
    let distance = |c: [f32; 3]| {
        avoid
            .iter()
            .map(|a| ((c[0] - a[0]).powi(2) + (c[1] - a[1]).powi(2) + (c[2] - a[2]).powi(2)).sqrt())
            .fold(f32::INFINITY, f32::min)
    };
    let mut best = color(rng, preset);
    for _ in 0..64 {
        if distance(best) >= min {
            return best;
        }
        let c = color(rng, preset);
        if distance(c) > distance(best) {
            best = c;
        }
    }
    best
}

/// A random surface of the preset.
pub fn surface(rng: &mut ChaCha8Rng, preset: Preset, scale: std::ops::Range<f32>) -> Surface {
    let pattern = match preset {
        Preset::Train => [
            Pattern::Solid,
            Pattern::Checker,
            Pattern::Stripes,
            Pattern::Noise,
        ][rng.random_range(0..4)],
        Preset::Ood => [Pattern::Rings, Pattern::Dots][rng.random_range(0..2)],
    };
    Surface {
        pattern,
        color_a: color(rng, preset),
        color_b: color(rng, preset),
        scale: rng.random_range(scale),
    }
}

/// Draws an episode's appearance. `floor_scale` is the pattern period range of the floor.
pub fn appearance(
    rng: &mut ChaCha8Rng,
    preset: Preset,
    floor_scale: std::ops::Range<f32>,
) -> Appearance {
    let floor = surface(rng, preset, floor_scale.clone());
    let background = surface(rng, preset, floor_scale.start * 2.0..floor_scale.end * 2.0);
    let azimuth = rng.random_range(0.0..std::f32::consts::TAU);
    let elevation = rng.random_range(30f32..80.0).to_radians();
    let tint = [0; 3].map(|_| rng.random_range(0.85f32..1.0));
    let ambient = rng.random_range(0.3f32..0.5);
    let light = Light {
        direction: [
            elevation.cos() * azimuth.cos(),
            elevation.cos() * azimuth.sin(),
            elevation.sin(),
        ],
        color: tint,
        intensity: rng.random_range(0.5..1.0),
        ambient: tint.map(|t| t * ambient),
    };
    let max_roll: f32 = match preset {
        Preset::Train => 2.0,
        Preset::Ood => 20.0,
    };
    Appearance {
        preset,
        floor,
        background,
        light,
        sky: color(rng, preset),
        roll: rng.random_range(-max_roll..=max_roll).to_radians(),
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    fn saturation_value(c: [f32; 3]) -> (f32, f32) {
        let max = c.iter().copied().fold(0.0, f32::max);
        let min = c.iter().copied().fold(1.0, f32::min);
        (if max > 0.0 { (max - min) / max } else { 0.0 }, max)
    }

    #[test]
    fn presets_do_not_overlap() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..500 {
            let (s, v) = saturation_value(color(&mut rng, Preset::Train));
            assert!(s <= 0.8 + 1e-4 && v <= 0.85 + 1e-4, "{s} {v}");
            let (s, v) = saturation_value(color(&mut rng, Preset::Ood));
            assert!(s >= 0.92 - 1e-4 && v >= 0.92 - 1e-4, "{s} {v}");
            let train = appearance(&mut rng, Preset::Train, 0.1..0.5);
            assert!(!matches!(
                train.floor.pattern,
                Pattern::Rings | Pattern::Dots
            ));
            assert!(train.roll.abs() <= 2f32.to_radians() + 1e-6);
            let ood = appearance(&mut rng, Preset::Ood, 0.1..0.5);
            assert!(matches!(ood.floor.pattern, Pattern::Rings | Pattern::Dots));
            assert!(ood.roll.abs() <= 20f32.to_radians() + 1e-6);
        }
    }

    #[test]
    fn hsv_primaries() {
        assert_eq!(hsv(0.0, 1.0, 1.0), [1.0, 0.0, 0.0]);
        let g = hsv(1.0 / 3.0, 1.0, 1.0);
        assert!(g[1] > 0.99 && g[0] < 1e-5);
    }
}
