//! The tracing subscriber (being built).
