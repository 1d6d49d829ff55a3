//! TCN training in burn: the paper's network and its variants, triplet and n-pairs losses,
//! negative samplers (random, adjacent-phase, semi-hard, hard), the training loop with learning
//! curves and checkpoints, and an inference API that embeds images.
//!
//! Not built yet (issue #4). It reads datasets through `phasebench-dataset`; it does not
//! simulate or render.
