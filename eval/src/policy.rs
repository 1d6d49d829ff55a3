//! The nearest-neighbour policy over a reference sequence (paper §III-B).
//!
//! A reference sequence is the embedded robot-view frames of one held-out episode, in phase
//! order; the goal is one of its frames. At each step the robot's current image is embedded,
//! its nearest neighbour in the sequence is found, and the policy moves toward the goal along
//! the sequence (one phase forward or back: remove / add one object, pour in / out) or stops
//! once the neighbour is the goal frame. It also reports the distance of the current embedding
//! to the goal embedding (the paper's distance-to-go signal).

use serde::{Deserialize, Serialize};

/// What the policy asks the robot to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    /// Move one phase forward along the sequence (counting: remove one object from C;
    /// pouring: pour particles in).
    Forward,
    /// Move one phase back (counting: spread one object into C; pouring: pour out).
    Back,
    /// The nearest neighbour is the goal frame: the task is done.
    Stop,
}

/// One decision of the policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// Phase (index in the reference sequence) of the current image's nearest neighbour.
    pub nearest: usize,
    /// What to do.
    pub action: Action,
    /// L2 distance of the current embedding to the goal frame's.
    pub distance_to_goal: f32,
}

/// Errors building a policy.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PolicyError {
    /// The reference is empty or not `frames * dim` values.
    #[error("reference sequence: {values} values are not {frames} frames of width {dim}")]
    Shape {
        /// Values given.
        values: usize,
        /// Frames expected (at least 1).
        frames: usize,
        /// Width.
        dim: usize,
    },
    /// The goal is not a frame of the reference.
    #[error("goal phase {goal} is not in the reference sequence of {frames} frames")]
    Goal {
        /// The goal asked for.
        goal: usize,
        /// Frames in the reference.
        frames: usize,
    },
}

/// The nearest-neighbour policy toward `goal` along an embedded reference sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct NnPolicy {
    reference: Vec<f32>,
    dim: usize,
    goal: usize,
}

impl NnPolicy {
    /// `reference`: `[frames, dim]` embeddings in phase order; `goal`: a phase of it.
    pub fn new(reference: Vec<f32>, dim: usize, goal: usize) -> Result<Self, PolicyError> {
        let frames = reference.len().checked_div(dim).unwrap_or(0);
        if dim == 0 || frames == 0 || frames * dim != reference.len() {
            return Err(PolicyError::Shape {
                values: reference.len(),
                frames,
                dim,
            });
        }
        if goal >= frames {
            return Err(PolicyError::Goal { goal, frames });
        }
        Ok(Self {
            reference,
            dim,
            goal,
        })
    }

    /// Frames in the reference sequence.
    pub fn frames(&self) -> usize {
        self.reference.len() / self.dim
    }

    /// The goal phase.
    pub fn goal(&self) -> usize {
        self.goal
    }

    fn frame(&self, phase: usize) -> &[f32] {
        &self.reference[phase * self.dim..(phase + 1) * self.dim]
    }

    /// The decision for the current embedding `current` (`[dim]`). Ties between equally near
    /// frames go to the lower phase ([`phasebench_metrics::nearest`], the rule the offline
    /// metrics score).
    ///
    /// # Panics
    /// If `current` is not `dim` wide.
    pub fn decide(&self, current: &[f32]) -> Decision {
        assert_eq!(current.len(), self.dim, "embedding width");
        let (nearest, _) =
            phasebench_metrics::nearest(current, self.reference.chunks_exact(self.dim))
                .expect("a policy has at least one frame");
        let action = match nearest.cmp(&self.goal) {
            std::cmp::Ordering::Less => Action::Forward,
            std::cmp::Ordering::Greater => Action::Back,
            std::cmp::Ordering::Equal => Action::Stop,
        };
        Decision {
            nearest,
            action,
            distance_to_goal: phasebench_metrics::sq_dist(current, self.frame(self.goal)).sqrt(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Five frames on a line: phase p at (p, 0).
    fn policy(goal: usize) -> NnPolicy {
        let reference = (0..5u8).flat_map(|p| [f32::from(p), 0.0]).collect();
        NnPolicy::new(reference, 2, goal).unwrap()
    }

    #[test]
    fn moves_toward_the_goal_and_stops_there() {
        let p = policy(3);
        let d = p.decide(&[0.9, 0.2]);
        assert_eq!((d.nearest, d.action), (1, Action::Forward));
        assert!((d.distance_to_goal - (2.1f32 * 2.1 + 0.04).sqrt()).abs() < 1e-6);
        assert_eq!(p.decide(&[4.2, 0.0]).action, Action::Back);
        let at = p.decide(&[3.1, -0.1]);
        assert_eq!((at.nearest, at.action), (3, Action::Stop));
        // Halfway between phases 1 and 2: the lower one.
        assert_eq!(p.decide(&[1.5, 0.0]).nearest, 1);
        assert_eq!(policy(0).decide(&[0.0, 0.0]).action, Action::Stop);
    }

    #[test]
    fn the_distance_to_go_shrinks_along_the_sequence() {
        let p = policy(4);
        let d: Vec<f32> = (0..5u8)
            .map(|x| p.decide(&[f32::from(x), 0.0]).distance_to_goal)
            .collect();
        assert_eq!(d, [4.0, 3.0, 2.0, 1.0, 0.0]);
    }

    #[test]
    fn bad_references_and_goals_are_refused() {
        assert_eq!(
            NnPolicy::new(vec![0.0; 5], 2, 0),
            Err(PolicyError::Shape {
                values: 5,
                frames: 2,
                dim: 2
            })
        );
        assert!(NnPolicy::new(Vec::new(), 2, 0).is_err());
        assert!(NnPolicy::new(vec![0.0; 4], 0, 0).is_err());
        assert_eq!(
            NnPolicy::new(vec![0.0; 4], 2, 2),
            Err(PolicyError::Goal { goal: 2, frames: 2 })
        );
    }
}
