//! Choosing a stream's parameters (step, caps, box) from a measured input, apart from encoding,
//! so that a tractogram larger than memory can be measured in one streamed pass and encoded in
//! a second one with the same result as [`crate::encode`] on the whole of it.

use crate::{
    paper_cap_deg, BoxTransform, CodecError, EncodeParams, InputMeasure, Irregular, Mode,
    StepChoice, StreamParams, BEST_CAPS_DEG, MAX_CAP_DEG, PAPER_MAX_CAP_DEG,
};

/// What [`crate::encode`] decides before encoding: refuses non-constant or mixed steps (naming
/// the worst streamline) unless `params.irregular` allows them, picks the step (the median
/// fiber's, per fiber, or fixed) and the cap table. `measure` covers every fiber in id order;
/// `box_transform` is [`BoxTransform::around`] all the points unless the caller fixes one.
pub fn plan_stream(
    params: &EncodeParams,
    m: &InputMeasure,
    box_transform: BoxTransform,
) -> Result<StreamParams, CodecError> {
    let bx = params.box_transform.unwrap_or(box_transform);
    let step_choice = params.step.unwrap_or(match params.mode {
        Mode::Paper => StepChoice::Global,
        Mode::Best => StepChoice::PerFiber,
    });
    if params.irregular == Irregular::Refuse {
        // the worst fiber beyond what the coordinates' precision explains
        let slack = crate::step_slack_mm(params.coordinate_precision_mm, bx.scale_mm);
        let mut worst: Option<(usize, f32)> = None;
        for (i, f) in m.fibers.iter().enumerate() {
            let s = f.spread_beyond(slack);
            if s > params.step_tolerance && worst.is_none_or(|w| s > w.1) {
                worst = Some((i, s));
            }
        }
        if let Some((i, _)) = worst {
            let f = &m.fibers[i];
            return Err(CodecError::StepNotConstant {
                fiber: i as u64,
                min_mm: f.min_step_mm,
                max_mm: f.max_step_mm,
                spread: f.spread(),
                tolerance: params.step_tolerance,
            });
        }
    }
    let global_mm = match step_choice {
        StepChoice::Fixed(s) => s,
        // no segment at all (only 0- or 1-point fibers): any step decodes them
        _ if m.mean_step_mm.is_nan() || m.mean_step_mm <= 0.0 => 1.0,
        // the median fiber's step: one odd fiber must not move the step of all the others
        _ => {
            let mut steps: Vec<f32> = m
                .fibers
                .iter()
                .filter(|f| f.segments > f.zero_segments)
                .map(|f| f.mean_step_mm)
                .collect();
            steps.sort_by(f32::total_cmp);
            steps[steps.len() / 2]
        }
    };
    if matches!(step_choice, StepChoice::Global | StepChoice::Fixed(_))
        && params.irregular == Irregular::Refuse
    {
        // name the fiber farthest from the step used, not the first one off
        let mut worst: Option<(usize, f32)> = None;
        for (i, f) in m.fibers.iter().enumerate() {
            let dev = (f.mean_step_mm - global_mm).abs() / global_mm.max(1e-12);
            if f.segments > f.zero_segments
                && dev > params.step_tolerance
                && worst.is_none_or(|w| dev > w.1)
            {
                worst = Some((i, dev));
            }
        }
        if let Some((i, _)) = worst {
            return Err(CodecError::MixedSteps {
                fiber: i as u64,
                fiber_step_mm: m.fibers[i].mean_step_mm,
                global_step_mm: global_mm,
            });
        }
    }
    let step = match step_choice {
        StepChoice::PerFiber => StepChoice::PerFiber,
        _ => StepChoice::Fixed(global_mm),
    };
    let max_cap = if params.mode == Mode::Paper {
        PAPER_MAX_CAP_DEG
    } else {
        MAX_CAP_DEG
    };
    let per_fiblet = params.mode == Mode::Best && params.per_fiblet_caps;
    let caps_deg = if per_fiblet {
        BEST_CAPS_DEG.to_vec()
    } else {
        let turn = m.max_turn_deg;
        // per-fiber steps: the shortest mean step needs the largest margin
        let d = match step {
            StepChoice::Fixed(s) => s,
            _ => m
                .fibers
                .iter()
                .filter(|f| f.segments > 0)
                .map(|f| f.mean_step_mm)
                .fold(f32::INFINITY, f32::min),
        };
        let d = if d.is_finite() && d > 0.0 { d } else { 1.0 };
        vec![paper_cap_deg(turn, d, bx.scale_mm).min(max_cap)]
    };
    Ok(StreamParams {
        mode: params.mode,
        points_per_fiblet: params.points_per_fiblet,
        box_transform: bx,
        step,
        caps_deg,
        compander_gamma: if params.mode == Mode::Paper {
            1.0
        } else {
            params.compander_gamma
        },
        per_fiblet_caps: per_fiblet,
        beam_width: if params.mode == Mode::Paper {
            1
        } else {
            params.beam_width
        },
        cap_search: params.cap_search,
        step_tolerance: params.step_tolerance,
        // already checked above, with the global-step rule
        irregular: Irregular::Encode,
        max_error: params.max_error,
    })
}

/// Combines the measures of consecutive chunks (fibers in id order) into the one
/// [`crate::measure`] gives for the whole input (same fields, same tie-breaks).
pub fn merge_measures(parts: impl IntoIterator<Item = InputMeasure>) -> InputMeasure {
    crate::input::summarise(parts.into_iter().flat_map(|m| m.fibers).collect())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn fiber(n: usize, step: f32, bend: f32, start: f32) -> Vec<[f32; 3]> {
        let mut p = vec![[start, 0.0, 0.0]];
        let mut dir = [1.0f32, 0.0];
        for i in 1..n {
            let a = bend * (i as f32).sin();
            dir = [
                dir[0] * a.cos() - dir[1] * a.sin(),
                dir[0] * a.sin() + dir[1] * a.cos(),
            ];
            let q = p[i - 1];
            p.push([q[0] + step * dir[0], q[1] + step * dir[1], q[2]]);
        }
        p
    }

    #[test]
    fn chunked_plan_and_encode_equal_the_whole() {
        let mut points = Vec::new();
        let mut offsets = vec![0u64];
        for k in 0..40 {
            points.extend(fiber(20 + 7 * k, 0.5, 0.02 + 0.003 * k as f32, k as f32));
            offsets.push(points.len() as u64);
        }
        for params in [EncodeParams::paper(), EncodeParams::best()] {
            let whole = crate::encode(&points, &offsets, &params).unwrap();
            let chunks: Vec<(Vec<[f32; 3]>, Vec<u64>)> = offsets
                .windows(2)
                .collect::<Vec<_>>()
                .chunks(9)
                .map(|c| {
                    let base = c[0][0];
                    let pts = points[base as usize..c[c.len() - 1][1] as usize].to_vec();
                    let offs = std::iter::once(0)
                        .chain(c.iter().map(|w| w[1] - base))
                        .collect();
                    (pts, offs)
                })
                .collect();
            let m = merge_measures(chunks.iter().map(|(p, o)| crate::measure(p, o).unwrap()));
            let sp = plan_stream(&params, &m, BoxTransform::around(&points)).unwrap();
            let mut enc = crate::Encoder::new(sp).unwrap();
            let mut blocks = Vec::new();
            let mut fibers = Vec::new();
            for (p, o) in &chunks {
                let c = enc.encode_fibers(p, o, fibers.len() as u64).unwrap();
                blocks.extend(c.blocks);
                fibers.extend(c.fibers);
            }
            assert_eq!(enc.header(), &whole.header, "{:?}", params.mode);
            assert_eq!(blocks, whole.blocks, "{:?}", params.mode);
            assert_eq!(fibers, whole.fibers, "{:?}", params.mode);
        }
    }

    #[test]
    fn a_non_constant_step_is_named_by_its_global_index() {
        let mut parts = Vec::new();
        for k in 0..3 {
            let mut p = fiber(30, 0.5, 0.01, 0.0);
            if k == 2 {
                // stretch one segment of the third chunk's only fiber
                for q in p.iter_mut().skip(10) {
                    q[0] += 0.2;
                }
            }
            parts.push(crate::measure(&p, &[0, 30]).unwrap());
        }
        let m = merge_measures(parts);
        let err = plan_stream(
            &EncodeParams::best(),
            &m,
            BoxTransform::around(&[[0.0; 3], [20.0; 3]]),
        )
        .unwrap_err();
        assert!(
            matches!(err, CodecError::StepNotConstant { fiber: 2, .. }),
            "{err}"
        );
    }
}
