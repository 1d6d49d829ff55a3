//! phasebench's metrics: the one copy of each rule that training's validation, `eval offline`,
//! the nearest-neighbour policy, the scorecard and the site share, in a crate below all of
//! them (it depends on the dataset format only). Every caller imports it from here.
//!
//! How well nearest neighbours, alignments and distances to a goal recover the task phase of
//! an embedding of held-out episodes:
//!
//! Every metric reads an [`Embeddings`] table (one row per (episode, view, phase), L2 distance)
//! and compares *different* episodes only, so that nothing is scored by matching an episode to
//! itself. A *sequence* is one (episode, view): its `num_phases` frames in phase order.
//!
//! - [`reference_sequence_nn`]: the policy's own question (paper §III-B). Each frame of a query
//!   sequence (view `query_view`) is matched to its nearest neighbour among the `num_phases`
//!   frames of a reference sequence of another episode (view `reference_view`); the predicted
//!   phase is the neighbour's. Exact-phase accuracy, mean |Δphase| and the confusion matrix,
//!   over every ordered pair of episodes.
//! - [`alignment()`]: per ordered pair of same-view sequences of different episodes, the
//!   nearest-neighbour alignment σ(i) of every frame i; the TCN *alignment error* (mean
//!   |σ(i) − i| / (num_phases − 1), 0 = perfect, as in Sermanet et al.) and *Kendall's τ* of
//!   (i, σ(i)) (tau-b, as TCC reports it; 1 = perfectly ordered).
//!
//! **Undefined correlations count as 0** (issue #24; OpenGVL's convention for VOC): a pair
//! whose τ or ρ is undefined (every frame aligned to one frame; every distance equal) enters
//! the mean as 0, and the count of such pairs is reported beside it. Leaving them out would
//! let an embedder score better the more it collapses.
//! - [`value_order`]: the distance-to-go signal. For a query sequence and the goal frame (the
//!   last phase of a reference sequence of another episode), `d(p)` = distance of frame p to the
//!   goal; the *Value-Order Correlation* is Spearman's ρ of (p, −d(p)) (as GVL/OpenGVL define
//!   VOC: 1 when the distance shrinks monotonically toward the goal); the curves' per-phase mean
//!   and standard deviation too.
//!
//! Modules: [`embeddings`] (the table, the nearest-phase rule, the 1-NN statistics and the
//! value order), [`mod@alignment`], [`rank`] (rank statistics with ties).

pub mod alignment;
pub mod embeddings;
pub mod rank;

pub use alignment::{Alignment, alignment, alignment_of};
pub use embeddings::*;
pub use rank::{average_ranks, kendall_tau_b, mean, spearman_rho};
