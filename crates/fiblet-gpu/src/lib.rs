//! fiblet-gpu (being built).
