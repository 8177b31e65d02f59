//! Benchmark (not yet).
