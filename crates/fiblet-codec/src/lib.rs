//! fiblet-codec (being built).
