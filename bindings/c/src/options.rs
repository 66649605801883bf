//! `vidm_options`: what `vidm factor`'s flags choose, as a C struct, and the factorizer it builds
//! (built by the library's `FactorizerSettings`, as the Python binding's).

use crate::Fault;
use std::ffi::{c_char, CStr};
use std::path::PathBuf;
use vidm::gpu::{AdapterRequest, SchedulePolicy};
use vidm::pipeline::factor::settings::{FactorizerSettings, InpainterKind, ModelWeights, SegmenterSettings};
use vidm::pipeline::factor::{DotStyle, Factorizer};
use vidm::pipeline::segment::SegmentSize;
use vidm::pipeline::Precision;
use vidm::setting::{Setting, Worded, Words};

/// A factorizer's settings. Start from `vidm_options_default()` and change fields. Strings are
/// borrowed for the `vidm_factorizer_new` call only; NULL takes the default.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct VidmOptions {
    /// VIDM weights (the authors' .ckpt or a safetensors state dict). NULL: the bundled tiny example
    /// model (random weights, 64x64 frames: for trying the API, not for results).
    pub weights: *const c_char,
    /// The model's YAML config. NULL: embedded in the weights, else the built-in (the bundled
    /// model's own config when `weights` is NULL).
    pub config: *const c_char,
    /// "vidm" (NULL), "temporal" (the weight-free baseline; `weights` must then be NULL) or "ldm"
    /// (the single-frame LDM baseline: `weights` and `config` are inpainting_big's).
    pub inpainter: *const c_char,
    /// Adapter name substring, as `--adapter` (NULL: $VIDM_ADAPTER, else the best adapter).
    pub adapter: *const c_char,
    /// "f32" (NULL) or "f16" (needs SHADER_F16).
    pub precision: *const c_char,
    /// DDIM steps; 0 (the default): the model's own (VIDM 200, LDM 50).
    pub steps: u32,
    /// DDIM eta; NaN (the default): the model's own (VIDM 1, LDM 0).
    pub eta: f64,
    /// Noise seed (default 0).
    pub seed: u64,
    /// Targets sampled together (default 4).
    pub batch: u32,
    /// Frame rate of clips longer than one sample (default 30, as `vidm factor --fps`).
    pub fps: f64,
    /// Frame side of the temporal and LDM baselines (default 256; VIDM takes its model's).
    pub size: u32,
    /// Side of the square mask dilation kernel (default 7, as `--dilation`).
    pub dilation: u32,
    /// Radius in pixels of the dot at the agent's top-most point (default 5, as `--dot-radius`).
    pub dot_radius: u32,
    /// The dot's colour, R, G, B (default 0, 255, 0, as `--dot-colour`).
    pub dot_colour: [u8; 3],
    /// Non-zero: whole frames at their own resolution (as `--full-frame`); 0 (the default): the
    /// model's centre crop.
    pub full_frame: u8,
    /// A torchvision DeepLabV3 state dict (.pth, as `--segmenter`): it makes the masks from the
    /// frames, and calls then take `masks` NULL (masks and a segmenter at once are an error).
    /// NULL: no segmenter, masks are required.
    pub segmenter: *const c_char,
    /// The segmenter's pre-processing resizes the shorter side to this (default 520, as `--seg-size`).
    pub seg_size: u32,
    /// The segmenter's agent classes, `agent_class_count` of them (as `--agent-class`). NULL or 0:
    /// 1 of a 2-class model, 15 (person) of a 21-class one.
    pub agent_classes: *const u32,
    pub agent_class_count: usize,
    /// How kernel schedules are picked, as `--schedules`: NULL ($VIDM_SCHEDULE, else "cached": the
    /// table `vidm tune` wrote for this adapter, else each family's default), "default", "tune" or
    /// "tune:SECONDS" (time them in `vidm_factorizer_new`, then save the table), or
    /// "family=schedule,...". Calls never time anything, and every schedule gives the same bytes.
    pub schedules: *const c_char,
}

/// The library's defaults (those of `vidm factor`, with the bundled model when `weights` is NULL).
#[no_mangle]
pub extern "C" fn vidm_options_default() -> VidmOptions {
    let s = FactorizerSettings::default();
    let (steps, eta) = (s.steps.map_or(0, |n| n as u32), s.eta.unwrap_or(f64::NAN));
    VidmOptions {
        weights: std::ptr::null(),
        config: std::ptr::null(),
        inpainter: std::ptr::null(),
        adapter: std::ptr::null(),
        precision: std::ptr::null(),
        steps,
        eta,
        seed: s.seed,
        batch: s.batch as u32,
        fps: s.clip_fps(),
        size: s.size as u32,
        dilation: s.dilation as u32,
        dot_radius: s.dot.radius as u32,
        dot_colour: s.dot.colour,
        full_frame: s.full_frame as u8,
        segmenter: std::ptr::null(),
        seg_size: SegmenterSettings::default_size().side as u32,
        agent_classes: std::ptr::null(),
        agent_class_count: 0,
        schedules: std::ptr::null(),
    }
}

/// `s` as UTF-8, None when NULL.
unsafe fn string(s: *const c_char, field: &str) -> Result<Option<String>, Fault> {
    if s.is_null() {
        return Ok(None);
    }
    CStr::from_ptr(s).to_str().map(|s| Some(s.to_string())).map_err(|_| Fault::arg(format!("options.{field} is not UTF-8")))
}

/// The library's settings `o` describes.
pub unsafe fn settings(o: &VidmOptions) -> Result<FactorizerSettings, Fault> {
    let defaults = FactorizerSettings::default();
    let precision = string(o.precision, "precision")?.map_or(Ok(defaults.precision), |p| Precision::parse(&p)).map_err(Fault::from)?;
    let inpainter = string(o.inpainter, "inpainter")?.map_or(Ok(defaults.inpainter), |i| InpainterKind::parse(&i)).map_err(Fault::from)?;
    let schedules = string(o.schedules, "schedules")?
        .map(|spec| SchedulePolicy::parse(&spec))
        .transpose()
        .map_err(|e| Fault::arg(e.render(Words::C)))?;
    let segmenter = match string(o.segmenter, "segmenter")? {
        None => None,
        Some(weights) => {
            let agent_classes: Vec<usize> = match (o.agent_classes.is_null(), o.agent_class_count) {
                (_, 0) => Vec::new(),
                (true, n) => return Err(Fault::arg(format!("options.agent_classes is NULL and options.agent_class_count {n}"))),
                (false, n) => {
                    let n = crate::array_len::<u32>(n, "options.agent_class_count")?;
                    std::slice::from_raw_parts(o.agent_classes, n).iter().map(|&c| c as usize).collect()
                }
            };
            Some(SegmenterSettings {
                weights: PathBuf::from(weights),
                size: SegmentSize { side: o.seg_size as usize, setting: Setting::SegmenterSize },
                agent_classes,
            })
        }
    };
    Ok(FactorizerSettings {
        inpainter,
        weights: string(o.weights, "weights")?.map_or(ModelWeights::Bundled, |w| ModelWeights::File(PathBuf::from(w))),
        config: string(o.config, "config")?.map(PathBuf::from),
        adapter: AdapterRequest { schedules, ..AdapterRequest::from_arg_or_env(string(o.adapter, "adapter")?) },
        precision,
        steps: (o.steps != 0).then_some(o.steps as usize),
        eta: (!o.eta.is_nan()).then_some(o.eta),
        seed: o.seed,
        batch: o.batch as usize,
        size: o.size as usize,
        dilation: o.dilation as usize,
        dot: DotStyle { radius: o.dot_radius as usize, colour: o.dot_colour },
        full_frame: o.full_frame != 0,
        fps: Some(o.fps),
        segmenter,
    })
}

/// The factorizer `o` asks for and the frame rate of its clips.
pub unsafe fn build(o: &VidmOptions) -> Result<(Factorizer, f64), Fault> {
    let settings = settings(o)?;
    let factorizer = settings.build()?;
    Ok((factorizer, settings.clip_fps()))
}

#[cfg(test)]
mod tests {
    //! The C ABI's half of the front-end parity (issue 21): `vidm_options_default()` is the
    //! library's settings, and every field reaches its setting.
    use super::*;
    use std::ffi::CString;
    use vidm::model::config::ModelKind;
    use vidm::pipeline::factor::settings::DEFAULT_FPS;

    #[test]
    fn defaults_are_the_librarys() {
        let o = vidm_options_default();
        let s = unsafe { settings(&o) }.unwrap();
        assert_eq!(s, FactorizerSettings { adapter: s.adapter.clone(), fps: Some(DEFAULT_FPS), ..FactorizerSettings::default() });
        let (ldm, config) = (CString::new("ldm").unwrap(), CString::new("c.yaml").unwrap());
        let o = VidmOptions { inpainter: ldm.as_ptr(), weights: config.as_ptr(), config: config.as_ptr(), ..o };
        let sampling = unsafe { settings(&o) }.unwrap().sampling(ModelKind::Ldm);
        assert_eq!((sampling.steps, sampling.eta), (50, 0.0), "CompVis's inpaint.py: 50 steps, eta 0");
    }

    #[test]
    fn every_field_reaches_its_setting() {
        let (weights, seg) = (CString::new("w").unwrap(), CString::new("s.pth").unwrap());
        let classes = [2u32, 3];
        let o = VidmOptions {
            weights: weights.as_ptr(),
            steps: 9,
            eta: 0.5,
            seed: 3,
            batch: 2,
            fps: 50.0,
            size: 64,
            dilation: 3,
            dot_radius: 2,
            dot_colour: [1, 2, 3],
            full_frame: 1,
            segmenter: seg.as_ptr(),
            seg_size: 100,
            agent_classes: classes.as_ptr(),
            agent_class_count: 2,
            ..vidm_options_default()
        };
        let s = unsafe { settings(&o) }.unwrap();
        let expected = FactorizerSettings {
            weights: ModelWeights::File("w".into()),
            steps: Some(9),
            eta: Some(0.5),
            seed: 3,
            batch: 2,
            fps: Some(50.0),
            size: 64,
            dilation: 3,
            dot: DotStyle { radius: 2, colour: [1, 2, 3] },
            full_frame: true,
            segmenter: Some(SegmenterSettings {
                weights: "s.pth".into(),
                size: SegmentSize { side: 100, setting: Setting::SegmenterSize },
                agent_classes: vec![2, 3],
            }),
            adapter: s.adapter.clone(),
            ..FactorizerSettings::default()
        };
        assert_eq!(s, expected);
    }
}
