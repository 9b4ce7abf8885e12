//! fiblet-synth (being built).
