//! The paper-mode encoder on the GPU (`shaders/encode_paper.comp.glsl`, one block a thread).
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
use fiblet_codec::{BlockJob, EncodedChunk, Encoder, OffloadResult, OffloadTables};

use crate::buffer::{Buffer, MemoryLocation};
use crate::context::Context;
use crate::error::{GpuError, Result};
use crate::pipeline::{Binding, Descriptor, Pipeline};
use crate::timestamps::Timestamps;

/// The committed SPIR-V of the encoder.
pub const ENCODE_PAPER_COMP: &[u8] = include_bytes!("../../../shaders/spv/encode_paper.comp.spv");

const WORKGROUP: u32 = 64;
const PUSH_BYTES: u32 = 32;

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
    lut: Buffer,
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
        if tables.lut.len() != 256 {
            return Err(GpuError::Parameter(format!(
                "a rotation table of {} entries (256 expected)",
                tables.lut.len()
            )));
        }
        let bindings: Vec<Binding> = (0..6).map(Binding::storage_buffer).collect();
        let pipeline = Pipeline::compute(ctx, ENCODE_PAPER_COMP, &bindings, PUSH_BYTES)?;
        let lut: Vec<f32> = tables.lut.iter().flatten().copied().collect();
        let lut = Buffer::with_data(
            ctx,
            "encoder rotation table",
            vk::BufferUsageFlags::STORAGE_BUFFER,
            MemoryLocation::CpuToGpu,
            bytemuck::cast_slice(&lut),
        )?;
        Ok(GpuEncoder {
            ctx: ctx.clone(),
            pipeline,
            lut,
            tables,
        })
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

        let mut push = Vec::with_capacity(PUSH_BYTES as usize);
        push.extend_from_slice(&self.tables.ratio.to_le_bytes());
        push.extend_from_slice(&(jobs.len() as u32).to_le_bytes());
        push.extend_from_slice(&(words as u32).to_le_bytes());
        for v in self.tables.origin_mm {
            push.extend_from_slice(&v.to_le_bytes());
        }
        push.extend_from_slice(&self.tables.scale_mm.to_le_bytes());
        let stamps = Timestamps::new(&self.ctx, 2)?;
        let groups = (jobs.len() as u32).div_ceil(WORKGROUP);
        let max_groups = 65535u32;
        crate::command::submit(&self.ctx, |cmd| {
            stamps.reset(cmd);
            stamps.write(cmd, vk::PipelineStageFlags2::TOP_OF_PIPE, 0);
            self.pipeline.bind(cmd);
            self.pipeline.push_descriptors(
                cmd,
                &[
                    Descriptor::Buffer(0, &job_buf),
                    Descriptor::Buffer(1, &point_buf),
                    Descriptor::Buffer(2, &self.lut),
                    Descriptor::Buffer(3, &block_buf),
                    Descriptor::Buffer(4, &status_buf),
                    Descriptor::Buffer(5, &error_buf),
                ],
            );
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
