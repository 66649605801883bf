//! One request through the device. Each frame the orders use is uploaded and encoded once into a
//! device store (or copied there from the latent an earlier call of its sequence kept, `latents.rs`);
//! each batch's cond is assembled from the store and the downsampled masks by buffer copies, sampled, decoded row by row into one output buffer, and that buffer comes back in one
//! readback: the chain encoder -> cond -> sampler -> decoder never passes through the host.

use super::request::{InpaintRequest, Inpainted, Intermediates, Noise, RunReport, Transfers};
use super::{Engine, EngineError};
use crate::gpu::{Program, Tensor};
use crate::model::config::ModelKind;
use crate::pipeline::cancel::Cancel;
use crate::pipeline::preprocess::{ldm_composite, ldm_pixels, paste_back, to_pixels};
use crate::sampler::{DdimSampler, NoiseInput};
use std::ops::ControlFlow;
use std::time::Instant;

/// The noise of every row, sliced per batch.
enum RowNoise {
    /// All rows' draws: x_T (rows, C, h, w), noise (steps, rows, C, h, w).
    All { x_t: Vec<f32>, noise: Vec<f32>, rows: usize },
    /// One row's draws, repeated for every row.
    Shared { x_t: Vec<f32>, noise: Vec<f32> },
}

impl RowNoise {
    fn new(noise: &Noise, rows: usize, row: usize, steps: usize) -> Result<RowNoise, EngineError> {
        Ok(match noise {
            Noise::Seed(seed) => {
                let (x_t, noise) = NoiseInput::Seed(*seed).draws(rows * row, steps);
                RowNoise::All { x_t, noise, rows }
            }
            Noise::SharedSeed(seed) => {
                let (x_t, noise) = NoiseInput::Seed(*seed).draws(row, steps);
                RowNoise::Shared { x_t, noise }
            }
            Noise::Given { x_t, noise } => {
                let (want_x_t, want_noise) = (rows * row, steps * rows * row);
                if x_t.len() != want_x_t || noise.len() != want_noise {
                    return Err(EngineError::NoiseShape { x_t: x_t.len(), noise: noise.len(), rows, steps, want_x_t, want_noise });
                }
                RowNoise::All { x_t: x_t.clone(), noise: noise.clone(), rows }
            }
        })
    }

    /// (x_T, noise) of rows `first..first + count`, laid out as a batch of `count`.
    fn rows(&self, first: usize, count: usize) -> (Vec<f32>, Vec<f32>) {
        match self {
            RowNoise::All { x_t, noise, rows } => {
                let row = x_t.len() / rows;
                let block = |data: &[f32]| -> Vec<f32> {
                    data.chunks(rows * row).flat_map(|b| b[first * row..(first + count) * row].iter().copied()).collect()
                };
                (block(x_t), block(noise))
            }
            RowNoise::Shared { x_t, noise } => {
                (x_t.repeat(count), noise.chunks_exact(x_t.len()).flat_map(|step| step.repeat(count)).collect())
            }
        }
    }
}

/// The frames of a request on the device: encoded latents and downsampled masks, one slot per
/// frame that some order uses.
struct FrameStore {
    /// Slot of each request frame (None: unused).
    slot: Vec<Option<usize>>,
    /// (slots, embed, h, w)
    encoded: Tensor,
    /// (slots, h, w): the mask channel at [::f, ::f] (spec §1.8).
    masks: Tensor,
}

/// Runs `record` into a fresh command encoder and submits it.
fn submit(engine: &Engine, record: impl FnOnce(&mut wgpu::CommandEncoder)) {
    let mut encoder = engine.gpu.wgpu().create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("vidm.chain") });
    record(&mut encoder);
    engine.gpu.queue().submit([encoder.finish()]);
}

/// One compute pass of `program` in `encoder`.
fn pass(encoder: &mut wgpu::CommandEncoder, program: &Program) {
    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("vidm"), timestamp_writes: None });
    program.encode(&mut pass);
}

fn count_upload(t: &mut Transfers, values: usize) {
    t.uploads += 1;
    t.upload_bytes += 4 * values as u64;
}

fn count_readback(t: &mut Transfers, values: usize) {
    t.readbacks += 1;
    t.readback_bytes += 4 * values as u64;
}

impl Engine {
    /// The batch split of `rows` rows, decided here for every route: the largest batch up to
    /// `max_batch` (all rows when None) whose step fits the adapter ([`Engine::batch_that_fits`]),
    /// then the rows in chunks of it. Records the samplers it needs.
    pub fn plan_batches(&mut self, rows: usize, max_batch: Option<usize>, steps: usize) -> Result<Vec<usize>, EngineError> {
        let want = match max_batch {
            Some(0) => return Err(EngineError::ZeroBatch),
            Some(b) => b.min(rows),
            None => rows,
        };
        if rows == 0 {
            return Ok(Vec::new());
        }
        let fit = self.batch_that_fits(want, steps)?;
        let batches: Vec<usize> = (0..rows).step_by(fit).map(|first| fit.min(rows - first)).collect();
        for &b in &batches {
            self.sampler(b, steps)?;
        }
        Ok(batches)
    }

    /// The request's frames and orders fit the model (named errors, before any GPU work); an LDM
    /// engine is recorded for the request's image size.
    fn check(&mut self, req: &InpaintRequest) -> Result<(), EngineError> {
        let t = self.cfg.unet.frames;
        let dims = |f: &crate::pipeline::preprocess::PreparedFrame| (f.rgb.width, f.rgb.height);
        if let Some((frame, f)) = req.frames.iter().enumerate().find(|(_, f)| dims(f) != (f.mask.width, f.mask.height)) {
            let (mask_width, mask_height) = (f.mask.width, f.mask.height);
            return Err(EngineError::MaskSize { frame, width: f.rgb.width, height: f.rgb.height, mask_width, mask_height });
        }
        match self.cfg.kind {
            ModelKind::Vidm => {
                let s = self.cfg.image_size();
                if let Some((frame, f)) = req.frames.iter().enumerate().find(|(_, f)| dims(f) != (s, s)) {
                    return Err(EngineError::FrameSize { frame, width: f.rgb.width, height: f.rgb.height, size: s });
                }
            }
            ModelKind::Ldm => {
                let Some(first) = req.frames.first() else { return Ok(()) };
                let (width0, height0) = dims(first);
                if let Some((frame, f)) = req.frames.iter().enumerate().find(|(_, f)| dims(f) != (width0, height0)) {
                    return Err(EngineError::MixedSizes { frame, width: f.rgb.width, height: f.rgb.height, width0, height0 });
                }
                self.record_for(height0, width0)?;
            }
        }
        if let Some((row, o)) = req.orders.iter().enumerate().find(|(_, o)| o.len() != t || o.iter().any(|&f| f >= req.frames.len())) {
            return Err(EngineError::Order { row, order: o.clone(), per_sample: t, frames: req.frames.len() });
        }
        Ok(())
    }

    /// Inpaints the last frame of each of the request's orders. `progress(done, total)` counts DDIM
    /// steps across all batches; after each, a requested [`InpaintRequest::cancel`] stops the run
    /// with [`EngineError::Cancelled`] (no rows are returned).
    pub fn run(
        &mut self,
        req: &InpaintRequest,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<(Vec<Inpainted>, RunReport), EngineError> {
        self.check(req)?;
        let schedule = self.schedule(req.steps, req.eta)?;
        let (steps, rows) = (schedule.len(), req.orders.len());
        let latent_row = self.cfg.unet.out_channels * self.latent_size().iter().product::<usize>();
        let noise = RowNoise::new(&req.noise, rows, latent_row, steps)?;
        let batches = self.plan_batches(rows, req.max_batch, steps)?;
        let mut report = RunReport { adapter: self.gpu.device.describe(), steps, ..Default::default() };
        if let Some(&largest) = batches.iter().max() {
            let s = &self.samplers[&(largest, steps)];
            (report.dispatches_per_step, report.plan_bytes) = (s.dispatches(), s.activation_bytes);
        }
        report.batches = batches.clone();
        if rows == 0 {
            return Ok((Vec::new(), report));
        }
        let started = Instant::now();
        let (store, fresh) = self.encode_frames(req, &mut report)?;
        report.times.encode = started.elapsed();
        let mut out = Vec::with_capacity(rows);
        let mut first = 0;
        for (i, &batch) in batches.iter().enumerate() {
            let started = Instant::now();
            let sampler = &self.samplers[&(batch, steps)];
            let orders = &req.orders[first..first + batch];
            self.assemble_cond(sampler, &store, orders);
            let (x_t, z) = noise.rows(first, batch);
            count_upload(&mut report.transfers, x_t.len());
            count_upload(&mut report.transfers, z.len());
            sampler.set_noise(NoiseInput::Given { x_t, noise: z })?;
            let cond = if req.keep_intermediates {
                count_readback(&mut report.transfers, sampler.cond().numel());
                Some(sampler.cond().read_f32(&self.gpu)?)
            } else {
                None
            };
            let (total, mut done) = (batches.len() * steps, 0);
            let stopped = sampler.iterate(&schedule, &mut |s| {
                done = i * steps + s;
                progress(done, total);
                match req.cancel.as_ref().is_some_and(Cancel::requested) {
                    true => ControlFlow::Break(()),
                    false => ControlFlow::Continue(()),
                }
            })?;
            if stopped.is_break() {
                return Err(EngineError::Cancelled { done, total, unit: "DDIM steps" });
            }
            report.transfers.step_writes += steps;
            report.times.sample += started.elapsed();
            let started = Instant::now();
            out.extend(self.decode_batch(req, sampler, orders, cond, &mut report.transfers)?);
            report.times.decode += started.elapsed();
            first += batch;
        }
        if let Some(keys) = req.keys {
            self.latents.keep(keys, self.frame, fresh);
        }
        Ok((out, report))
    }

    /// Uploads and encodes every frame some order uses, once, into a device store; a keyed
    /// request's frames whose latent was kept are copied there instead. Also returns, for a keyed
    /// request, a copy of each fresh latent by frame, for [`super::latents::LatentRing::keep`] once
    /// the run succeeds.
    fn encode_frames(&self, req: &InpaintRequest, report: &mut RunReport) -> Result<(FrameStore, Vec<(usize, Tensor)>), EngineError> {
        let mut used = vec![false; req.frames.len()];
        req.orders.iter().flatten().for_each(|&f| used[f] = true);
        let mut slot = vec![None; req.frames.len()];
        let mut next = 0;
        for (f, _) in used.iter().enumerate().filter(|(_, &u)| u) {
            slot[f] = Some(next);
            next += 1;
        }
        let (e, [h, w]) = (self.cfg.vq.embed_dim, self.latent_size());
        let factor = self.cfg.vq_factor();
        let encoded = Tensor::zeros(&self.gpu, &[next, e, h, w], "encoded frames")?;
        let masks: Vec<f32> = req.frames.iter().zip(&used).filter(|(_, &u)| u).flat_map(|(f, _)| f.mask_down(factor)).collect();
        count_upload(&mut report.transfers, masks.len());
        let masks = Tensor::from_f32(&self.gpu, &masks, &[next, h, w], "frame masks")?;
        let enc = self.encoder.tap("encoded").expect("recorded");
        let latent = e * h * w;
        let kept = |f: usize| req.keys.and_then(|keys| self.latents.get(keys, self.frame, f));
        let slots = slot.iter().enumerate().filter_map(|(f, s)| s.map(|s| (f, s)));
        let (from_kept, to_encode): (Vec<_>, Vec<_>) = slots.partition(|&(f, _)| kept(f).is_some());
        if !from_kept.is_empty() {
            submit(self, |encoder| {
                for &(f, s) in &from_kept {
                    kept(f).expect("partitioned").copy_to(encoder, 0, &encoded, s * latent, latent);
                }
            });
        }
        report.kept_latents = from_kept.len();
        let mut fresh = Vec::new();
        for &(f, s) in &to_encode {
            let hand = self.encoder_input(&req.frames[f]);
            count_upload(&mut report.transfers, hand.len());
            self.encoder.input.write_f32(&self.gpu, &hand);
            let keep = match req.keys {
                Some(_) => Some(Tensor::zeros(&self.gpu, &[e, h, w], "kept latent")?),
                None => None,
            };
            submit(self, |encoder| {
                pass(encoder, &self.encoder.program);
                enc.copy_to(encoder, 0, &encoded, s * latent, latent);
                if let Some(k) = &keep {
                    enc.copy_to(encoder, 0, k, 0, latent);
                }
            });
            fresh.extend(keep.map(|k| (f, k)));
            report.encoded_frames += 1;
            // Bounds the queued uploads to one frame.
            self.gpu.wait()?;
            if req.cancel.as_ref().is_some_and(Cancel::requested) {
                return Err(EngineError::Cancelled { done: report.encoded_frames, total: to_encode.len(), unit: "frame encodings" });
            }
        }
        Ok((FrameStore { slot, encoded, masks }, fresh))
    }

    /// cond (B, T, embed + 1, h, w) of a batch: per row and slot, the frame's encoded latent then
    /// its downsampled mask, copied on the device.
    fn assemble_cond(&self, sampler: &DdimSampler, store: &FrameStore, orders: &[Vec<usize>]) {
        let (e, hh) = (self.cfg.vq.embed_dim, self.latent_size().iter().product::<usize>());
        let cond = sampler.cond();
        assert_eq!(cond.numel(), orders.iter().map(|o| o.len()).sum::<usize>() * (e + 1) * hh, "cond layout");
        submit(self, |encoder| {
            for (k, &f) in orders.iter().flatten().enumerate() {
                let s = store.slot[f].expect("every ordered frame is encoded");
                let at = k * (e + 1) * hh;
                store.encoded.copy_to(encoder, s * e * hh, cond, at, e * hh);
                store.masks.copy_to(encoder, s * hh, cond, at + e * hh, hh);
            }
        });
    }

    /// Decodes each row of the sampler's x into one output buffer (image, then latent, per row),
    /// reads it back once and pastes the targets back.
    fn decode_batch(
        &self,
        req: &InpaintRequest,
        sampler: &DdimSampler,
        orders: &[Vec<usize>],
        cond: Option<Vec<f32>>,
        transfers: &mut Transfers,
    ) -> Result<Vec<Inpainted>, EngineError> {
        let [height, width] = self.frame_size();
        let (image, latent, codes) = (3 * height * width, sampler.x().numel() / orders.len(), self.latent_size().iter().product::<usize>());
        let row = image + latent;
        let out = Tensor::zeros(&self.gpu, &[orders.len(), row], "decoded rows")?;
        let kept_codes = if req.keep_intermediates {
            Some(Tensor::from_u32(&self.gpu, &vec![0; orders.len() * codes], &[orders.len() * codes], "codes")?)
        } else {
            None
        };
        let (img_tap, codes_tap) = (self.decoder.tap("image").expect("recorded"), self.decoder.tap("codes").expect("recorded"));
        for r in 0..orders.len() {
            submit(self, |encoder| {
                sampler.x().copy_to(encoder, r * latent, &self.decoder.input, 0, latent);
                pass(encoder, &self.decoder.program);
                img_tap.copy_to(encoder, 0, &out, r * row, image);
                sampler.x().copy_to(encoder, r * latent, &out, r * row + image, latent);
                if let Some(k) = &kept_codes {
                    codes_tap.copy_to(encoder, 0, k, r * codes, codes);
                }
            });
        }
        count_readback(transfers, out.numel());
        let values = out.read_f32(&self.gpu)?;
        if values.chunks_exact(row).any(|r| r[image..].iter().any(|v| !v.is_finite())) {
            return Err(EngineError::NonFinite { precision: self.precision });
        }
        let codes_row = codes;
        let codes = match &kept_codes {
            Some(k) => {
                count_readback(transfers, k.numel());
                Some(k.read_u32(&self.gpu)?)
            }
            None => None,
        };
        let cond_row = cond.as_ref().map_or(0, |c| c.len() / orders.len());
        Ok(orders
            .iter()
            .zip(values.chunks_exact(row))
            .enumerate()
            .map(|(r, (order, v))| {
                let target = &req.frames[*order.last().expect("checked length")];
                let (generated, result) = match self.cfg.kind {
                    ModelKind::Vidm => {
                        let generated = to_pixels(&v[..image], width, height);
                        let result = paste_back(&target.rgb, &generated, &target.mask);
                        (generated, result)
                    }
                    ModelKind::Ldm => (ldm_pixels(&v[..image], width, height), ldm_composite(&target.rgb, &v[..image], &target.mask)),
                };
                let kept = codes.as_ref().zip(cond.as_ref()).map(|(c, k)| Intermediates {
                    cond: k[r * cond_row..(r + 1) * cond_row].to_vec(),
                    latent: v[image..].to_vec(),
                    codes: c[r * codes_row..(r + 1) * codes_row].to_vec(),
                    decoded: v[..image].to_vec(),
                });
                Inpainted { order: order.clone(), generated, result, kept }
            })
            .collect())
    }
}
