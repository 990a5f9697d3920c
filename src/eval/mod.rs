//! Evaluation protocols, metrics, tables and plots.
