//! Typed, layered configuration (being built).
