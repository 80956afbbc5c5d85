//! `sscnav`: sscnav-rs from Python.
//!
//! [`core`] is the environment in plain Rust (episodes, houses, actions, observations into
//! caller-owned buffers, Gymnasium's autoreset), tested by `cargo test --workspace` without
//! Python. With the `extension` feature (maturin turns it on, see `pyproject.toml`) the
//! module `sscnav._sscnav` wraps it for Python with PyO3: the cores behind
//! `sscnav.ObjectNavEnv` / `sscnav.VectorEnv`, and `evaluate`, which runs `actor eval`'s
//! evaluator ([`actor::eval::evaluate_with`]) on a Python policy or a Rust agent handle.

pub mod core;

#[cfg(feature = "extension")]
mod py;
