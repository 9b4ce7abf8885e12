//! Encoding with a progress bar: what `render` (and the commands that draw through it) show
//! while they compress a non-`.fiblet` input on the fly. The tractogram is encoded chunk by
//! chunk through the streaming [`fiblet_codec::Encoder`] with the plan [`fiblet_codec::encode`]
//! makes, so the result is the same stream bit for bit; the bar is drawn on a terminal only.

use fiblet_codec::{CodecError, EncodeParams, Encoded};

/// Points per chunk between two updates of the bar.
const CHUNK_POINTS: usize = fiblet_format::open::ENCODE_CHUNK_POINTS;

/// A bar over `total` points on standard error (indicatif draws it only on a terminal).
pub fn points_bar(total: u64, msg: &str) -> indicatif::ProgressBar {
    let b = indicatif::ProgressBar::with_draw_target(
        Some(total),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} [{bar:30}] {pos}/{len} points ({per_sec}, {eta})",
    ) {
        b.set_style(style.progress_chars("=> "));
    }
    b.set_message(msg.to_string());
    b
}

/// [`fiblet_codec::encode`], chunk by chunk, moving `bar` by the points encoded.
pub fn encode(
    points: &[[f32; 3]],
    offsets: &[u64],
    params: &EncodeParams,
    bar: &indicatif::ProgressBar,
) -> Result<Encoded, CodecError> {
    encode_in_chunks(points, offsets, params, bar, CHUNK_POINTS)
}

fn encode_in_chunks(
    points: &[[f32; 3]],
    offsets: &[u64],
    params: &EncodeParams,
    bar: &indicatif::ProgressBar,
    chunk_points: usize,
) -> Result<Encoded, CodecError> {
    let enc = fiblet_format::open::encode_chunked(points, offsets, params, chunk_points, |done| {
        bar.set_position(done)
    })?;
    bar.finish_and_clear();
    Ok(enc)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// The chunked encode is `encode`'s stream bit for bit, and the bar reaches every point.
    #[test]
    fn chunked_encode_equals_encode_and_counts_every_point() {
        let params = fiblet_synth::SynthParams::new(300, 0.5);
        let demo = fiblet_synth::generate_range(&params, 0..300).unwrap();
        let (p, o) = (&demo.points, &demo.offsets);
        let params = EncodeParams {
            irregular: fiblet_codec::Irregular::Encode,
            ..Default::default()
        };
        let whole = fiblet_codec::encode(p, o, &params).unwrap();
        let bar = indicatif::ProgressBar::hidden();
        bar.set_length(p.len() as u64);
        // chunks of a few streamlines: many chunks
        let chunked = encode_in_chunks(p, o, &params, &bar, 500).unwrap();
        assert_eq!(bar.position(), p.len() as u64);
        assert!(chunked.blocks == whole.blocks);
        assert!(chunked.fibers == whole.fibers);
        assert_eq!(chunked.header, whole.header);
        assert_eq!(chunked.report.max_error_um, whole.report.max_error_um);
    }
}
