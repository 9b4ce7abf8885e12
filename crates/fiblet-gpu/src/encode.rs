//! The encoder's code search on the GPU, one block a thread: paper mode's greedy loop
//! (`shaders/encode_paper.comp.glsl`) or best mode's caps and beam search
//! (`shaders/encode_best.comp.glsl`).
//!
//! The codec prepares each chunk's blocks ([`fiblet_codec::Encoder::prepare_offload`]: the
//! fibers measured and checked, anchors, metadata and first frames written), the GPU runs every
//! block's closed loop, and the codec checks and assembles the result
//! ([`fiblet_codec::Encoder::finish_offload`]), so the stream, its report and its errors are the
//! codec's. [`encode_chunk`] does the three steps; [`GpuEncoder::run`] the middle one.
//!
//! The inputs and outputs live in host-visible memory that the shader reads and writes across
//! the bus: one pass over each byte, so staging copies would only add a second one.

use std::sync::Arc;
use std::time::Instant;

use ash::vk;
use fiblet_codec::{BlockJob, EncodedChunk, Encoder, Mode, OffloadResult, OffloadTables};

use crate::buffer::{Buffer, MemoryLocation};
use crate::context::Context;
use crate::error::{GpuError, Result};
use crate::pipeline::{Binding, Descriptor, Pipeline};
use crate::timestamps::Timestamps;

/// The committed SPIR-V of the encoders.
pub const ENCODE_PAPER_COMP: &[u8] = include_bytes!("../../../shaders/spv/encode_paper.comp.spv");
pub const ENCODE_BEST_COMP: &[u8] = include_bytes!("../../../shaders/spv/encode_best.comp.spv");

const WORKGROUP: u32 = 64;
const PAPER_PUSH_BYTES: u32 = 32;
const BEST_PUSH_BYTES: u32 = 56;

/// Where a chunk's time went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EncodeTiming {
    /// Copying the jobs and points into memory the GPU reads, in seconds.
    pub upload_s: f64,
    /// The dispatch by the GPU's timestamps (reading inputs and writing results across the bus
    /// included), in seconds.
    pub kernel_s: f64,
    /// Copying the results out, in seconds.
    pub download_s: f64,
}

/// The encoder pipeline and the tables of one stream.
pub struct GpuEncoder {
    ctx: Arc<Context>,
    pipeline: Pipeline,
    /// The stream's tables in the bindings the shader reads them from (2, then 6.. for best).
    tables_bound: Vec<(u32, Buffer)>,
    push: Vec<u8>,
    tables: OffloadTables,
}

impl GpuEncoder {
    /// Builds the pipeline for a stream; the device needs 64-bit floats in shaders.
    pub fn new(ctx: &Arc<Context>, tables: OffloadTables) -> Result<GpuEncoder> {
        if !ctx.info.shader_float64 {
            return Err(GpuError::MissingFeature {
                device: ctx.info.name.clone(),
                feature: "shaderFloat64 (the encoder's code choice runs in f64)".into(),
            });
        }
        let ncaps = tables.ratios.len();
        if tables.luts.len() != 256 * ncaps || ncaps == 0 || ncaps > 128 {
            return Err(GpuError::Parameter(format!(
                "rotation tables of {} entries for {ncaps} caps (256 a cap, 1 to 128 caps)",
                tables.luts.len(),
            )));
        }
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
        let table = |name: &str, bytes: &[u8]| {
            Buffer::with_data(ctx, name, storage, MemoryLocation::CpuToGpu, bytes)
        };
        let mut push = Vec::new();
        let (spv, push_bytes, lut_entries) = match tables.mode {
            Mode::Paper => {
                push.extend_from_slice(&tables.ratios[0].to_le_bytes());
                (ENCODE_PAPER_COMP, PAPER_PUSH_BYTES, 256)
            }
            Mode::Best => {
                if tables.beam_width as u32 > 8 || tables.candidates > 8 {
                    return Err(GpuError::Parameter(format!(
                        "beam {} with {} candidates: the GPU search keeps at most 8 of each",
                        tables.beam_width, tables.candidates
                    )));
                }
                push.extend_from_slice(&tables.disk_exponent.to_le_bytes());
                (ENCODE_BEST_COMP, BEST_PUSH_BYTES, tables.luts.len())
            }
        };
        let lut: Vec<f32> = tables.luts[..lut_entries]
            .iter()
            .flatten()
            .copied()
            .collect();
        let mut tables_bound = vec![(
            2,
            table("encoder rotation tables", bytemuck::cast_slice(&lut))?,
        )];
        if tables.mode == Mode::Best {
            let x: Vec<f64> = tables.search_x.iter().flatten().copied().collect();
            let y: Vec<f64> = tables.search_y.iter().flatten().copied().collect();
            tables_bound.extend([
                (
                    6,
                    table("encoder cap ratios", bytemuck::cast_slice(&tables.ratios))?,
                ),
                (
                    7,
                    table(
                        "encoder search codes",
                        bytemuck::cast_slice(&tables.search_codes),
                    )?,
                ),
                (8, table("encoder search x", bytemuck::cast_slice(&x))?),
                (9, table("encoder search y", bytemuck::cast_slice(&y))?),
                (
                    10,
                    table(
                        "encoder power table",
                        bytemuck::cast_slice(&tables.power_constants),
                    )?,
                ),
            ]);
        }
        let bindings: Vec<Binding> = (0..6)
            .chain(tables_bound.iter().map(|t| t.0).filter(|&b| b >= 6))
            .map(Binding::storage_buffer)
            .collect();
        let pipeline = Pipeline::compute(ctx, spv, &bindings, push_bytes)?;
        Ok(GpuEncoder {
            ctx: ctx.clone(),
            pipeline,
            tables_bound,
            push,
            tables,
        })
    }

    /// The push constants of a dispatch of `blocks` blocks.
    fn push_constants(&self, blocks: u32) -> Vec<u8> {
        let t = &self.tables;
        let mut push = self.push.clone();
        push.extend_from_slice(&blocks.to_le_bytes());
        push.extend_from_slice(&(t.block_words as u32).to_le_bytes());
        for v in t.origin_mm {
            push.extend_from_slice(&v.to_le_bytes());
        }
        push.extend_from_slice(&t.scale_mm.to_le_bytes());
        if t.mode == Mode::Best {
            let flags = t.per_fiblet_caps as u32 | ((t.disk_exponent == 0.5) as u32) << 1;
            for v in [
                t.ratios.len() as u32,
                t.beam_width as u32,
                t.cap_search as u32,
                flags,
                t.candidates,
                0,
            ] {
                push.extend_from_slice(&v.to_le_bytes());
            }
        }
        push
    }

    /// Runs the closed loop of every job; `points` are the chunk's, as the jobs index them.
    pub fn run(
        &self,
        jobs: &[BlockJob],
        points: &[[f32; 3]],
    ) -> Result<(OffloadResult, EncodeTiming)> {
        let words = self.tables.block_words as usize;
        if let Some(j) = jobs
            .iter()
            .find(|j| j.first_point as u64 + j.count as u64 > points.len() as u64)
        {
            return Err(GpuError::Parameter(format!(
                "a job reads points {}..{} of {}",
                j.first_point,
                j.first_point as u64 + j.count as u64,
                points.len()
            )));
        }
        let mut timing = EncodeTiming::default();
        if jobs.is_empty() {
            return Ok((
                OffloadResult {
                    squared_error_mm2: vec![0.0; points.len()],
                    ..OffloadResult::default()
                },
                timing,
            ));
        }
        let t = Instant::now();
        let job_words: Vec<u32> = jobs.iter().flat_map(|j| j.to_words()).collect();
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
        let upload = |name, bytes: &[u8]| {
            Buffer::with_data(&self.ctx, name, storage, MemoryLocation::CpuToGpu, bytes)
        };
        let job_buf = upload("encoder jobs", bytemuck::cast_slice(&job_words))?;
        let point_buf = upload("encoder points", bytemuck::cast_slice(points))?;
        let output = |name, bytes: usize| {
            Buffer::new(
                &self.ctx,
                &crate::buffer::BufferDesc {
                    name,
                    size: bytes.max(16) as u64,
                    usage: storage,
                    location: MemoryLocation::GpuToCpu,
                },
            )
        };
        let block_buf = output("encoded blocks", jobs.len() * words * 4)?;
        let status_buf = output("encoder status", jobs.len() * 4)?;
        let error_buf = output("encoder errors", points.len() * 8)?;
        timing.upload_s = t.elapsed().as_secs_f64();

        let push = self.push_constants(jobs.len() as u32);
        let stamps = Timestamps::new(&self.ctx, 2)?;
        let groups = (jobs.len() as u32).div_ceil(WORKGROUP);
        let max_groups = 65535u32;
        crate::command::submit(&self.ctx, |cmd| {
            stamps.reset(cmd);
            stamps.write(cmd, vk::PipelineStageFlags2::TOP_OF_PIPE, 0);
            self.pipeline.bind(cmd);
            let mut descriptors = vec![
                Descriptor::Buffer(0, &job_buf),
                Descriptor::Buffer(1, &point_buf),
                Descriptor::Buffer(3, &block_buf),
                Descriptor::Buffer(4, &status_buf),
                Descriptor::Buffer(5, &error_buf),
            ];
            descriptors.extend(
                self.tables_bound
                    .iter()
                    .map(|(b, buf)| Descriptor::Buffer(*b, buf)),
            );
            self.pipeline.push_descriptors(cmd, &descriptors);
            self.pipeline.push_constants(cmd, &push);
            crate::command::dispatch(
                &self.ctx,
                cmd,
                groups.min(max_groups),
                groups.div_ceil(max_groups),
                1,
            );
            stamps.write(cmd, vk::PipelineStageFlags2::COMPUTE_SHADER, 1);
            Ok(())
        })?;
        let ns = stamps.read_ns()?;
        timing.kernel_s = (ns[1] - ns[0]).max(0.0) * 1e-9;

        let t = Instant::now();
        let result = OffloadResult {
            blocks: bytemuck::cast_slice(block_buf.read()?)[..jobs.len() * words].to_vec(),
            status: bytemuck::cast_slice(status_buf.read()?)[..jobs.len()].to_vec(),
            squared_error_mm2: bytemuck::cast_slice(error_buf.read()?)[..points.len()].to_vec(),
        };
        timing.download_s = t.elapsed().as_secs_f64();
        Ok((result, timing))
    }
}

/// What [`encode_chunk`] can fail with: the codec refusing the input or the results, or the GPU.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error(transparent)]
    Codec(#[from] fiblet_codec::CodecError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

/// Encodes the next chunk of `encoder`'s stream on the GPU: prepare, run, finish.
pub fn encode_chunk(
    encoder: &mut Encoder,
    gpu: &GpuEncoder,
    points: &[[f32; 3]],
    offsets: &[u64],
    first_fiber_id: u64,
) -> std::result::Result<(EncodedChunk, EncodeTiming), EncodeError> {
    let chunk = encoder.prepare_offload(points, offsets, first_fiber_id)?;
    let (result, timing) = gpu.run(&chunk.jobs, points)?;
    Ok((encoder.finish_offload(chunk, &result)?, timing))
}
