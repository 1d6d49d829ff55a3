//! What the fill level alone permits under a pouring physics (issue #21): simulates the pouring
//! phases of `--episodes` worlds (no rendering), reads each phase's fill level
//! ([`PouringWorld::fill_level`]) and prints the reference-sequence 1-NN accuracy of the level
//! as the embedding, over every ordered pair of episodes, with the level per phase. The same
//! measure `lab/scripts/pouring_level_ceiling.py` takes of a rendered dataset's scene records, here
//! for physics that no dataset has yet.
//!
//! ```sh
//! cargo run -p phasebench-datagen --example pouring_levels -- \
//!     [--episodes 60] [--seed 1202] [--world-version 3] [--iterations 2] [--packing 0.82] \
//!     [--full-fill 0.9] [--settle 20,60] [--contact-hz 30]
//! ```
//! The physics is `--world-version`'s ([`PouringPhysics::of`]; default 3), the later flags
//! changing one of its parameters.

use std::time::Instant;

use phasebench_datagen::WorldVersion;
use phasebench_datagen::appearance::Preset;
use phasebench_datagen::sim::counting::UnitMeshes;
use phasebench_datagen::sim::pouring::{PER_PHASE, PouringPhysics, PouringWorld};
use phasebench_datagen::world::pouring_setup;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

const PHASES: usize = 16;

fn main() {
    let mut physics = PouringPhysics::V2;
    let (mut episodes, mut seed) = (60u64, 1202u64);
    let args: Vec<String> = std::env::args().skip(1).collect();
    for pair in args.chunks(2) {
        let [flag, value] = pair else {
            panic!("{pair:?}: expected --flag value pairs");
        };
        let bad = |e: &dyn std::fmt::Display| -> ! { panic!("{flag} {value}: {e}") };
        match flag.as_str() {
            "--episodes" => episodes = value.parse().unwrap_or_else(|e| bad(&e)),
            "--seed" => seed = value.parse().unwrap_or_else(|e| bad(&e)),
            "--world-version" => {
                let n: u32 = value.parse().unwrap_or_else(|e| bad(&e));
                physics = PouringPhysics::of(WorldVersion::try_from(n).unwrap_or_else(|e| bad(&e)));
            }
            "--iterations" => {
                physics.solver_iterations = value.parse().unwrap_or_else(|e| bad(&e));
            }
            "--contact-hz" => physics.contact_hz = Some(value.parse().unwrap_or_else(|e| bad(&e))),
            "--packing" => physics.packing = value.parse().unwrap_or_else(|e| bad(&e)),
            "--full-fill" => physics.full_fill = value.parse().unwrap_or_else(|e| bad(&e)),
            "--settle" => {
                let (a, b) = value.split_once(',').unwrap_or_else(|| bad(&"MIN,MAX"));
                physics.settle_steps = (
                    a.parse().unwrap_or_else(|e| bad(&e)),
                    b.parse().unwrap_or_else(|e| bad(&e)),
                );
            }
            _ => bad(&"unknown flag"),
        }
    }
    let start = Instant::now();
    let results: Vec<(Vec<f32>, usize, u32)> = (0..episodes)
        .into_par_iter()
        .map(|id| {
            let mut rng =
                ChaCha8Rng::seed_from_u64(phasebench_dataset::seed::episode_seed(seed, id));
            let setup = pouring_setup(&mut rng, Preset::Train);
            let mut world =
                PouringWorld::new(setup.cup, setup.particle_color, UnitMeshes::new(6), physics);
            let mut levels = vec![world.fill_level()];
            for _ in 1..PHASES {
                world.pour_in(PER_PHASE, &mut rng);
                levels.push(world.fill_level());
            }
            (levels, world.steps, world.count_in_cup())
        })
        .collect();
    let levels: Vec<&[f32]> = results.iter().map(|r| r.0.as_slice()).collect();
    let (mut hits, mut pairs, mut error) = (0usize, 0usize, 0usize);
    for (q, query) in levels.iter().enumerate() {
        for (r, reference) in levels.iter().enumerate() {
            if q == r {
                continue;
            }
            for (t, &l) in query.iter().enumerate() {
                // The first nearest, as numpy's argmin.
                let nn = (0..PHASES)
                    .min_by(|&a, &b| {
                        (reference[a] - l)
                            .abs()
                            .total_cmp(&(reference[b] - l).abs())
                            .then(a.cmp(&b))
                    })
                    .expect("16 phases");
                hits += usize::from(nn == t);
                error += nn.abs_diff(t);
                pairs += 1;
            }
        }
    }
    #[expect(clippy::cast_precision_loss, reason = "counts far below 2^23")]
    let (accuracy, mean_error) = (
        hits as f32 / pairs.max(1) as f32,
        error as f32 / pairs.max(1) as f32,
    );
    let steps: usize = results.iter().map(|r| r.1).sum();
    let overflowed = results
        .iter()
        .filter(|r| r.2 as usize != (PHASES - 1) * PER_PHASE)
        .count();
    println!(
        "{physics:?}\n{episodes} episodes: level 1-NN accuracy {accuracy:.3}, mean |delta phase| \
         {mean_error:.2}; {overflowed} lost particles; {steps} physics steps in {:.1} s",
        start.elapsed().as_secs_f32()
    );
    let mut line = String::from("level per phase (mean/std):");
    #[expect(clippy::cast_precision_loss, reason = "episode counts far below 2^23")]
    let n = levels.len() as f32;
    for t in 0..PHASES {
        let mean = levels.iter().map(|l| l[t]).sum::<f32>() / n;
        let var = levels.iter().map(|l| (l[t] - mean).powi(2)).sum::<f32>() / n;
        line += &format!(" {mean:.2}/{:.2}", var.sqrt());
    }
    println!("{line}");
}
