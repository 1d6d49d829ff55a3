//! Integration tests of the simulator, renderer and generator.

mod render;
mod resume;
