//! fiblet-format (being built).
