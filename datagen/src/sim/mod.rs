//! Physics worlds of the two tasks, stepped with rapier3d. World frame: metres, z up, the floor
//! (or table) at z = 0. Deterministic for a given seed: no wall clock, single-threaded stepping.

pub mod counting;
pub mod pouring;

use rapier3d::prelude::*;

/// Settling: stop once every dynamic body is (almost) still, or after `max_steps`.
pub(crate) fn settle(world: &mut PhysicsWorld, min_steps: usize, max_steps: usize) -> usize {
    let still = |world: &PhysicsWorld| {
        world.bodies.iter().all(|(_, b)| {
            !b.is_dynamic()
                || b.is_sleeping()
                || (b.linvel().length() < 0.01 && b.angvel().length() < 0.1)
        })
    };
    for step in 0..max_steps {
        world.step();
        if step + 1 >= min_steps && (step + 1) % 5 == 0 && still(world) {
            return step + 1;
        }
    }
    max_steps
}
