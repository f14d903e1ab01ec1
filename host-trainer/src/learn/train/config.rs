//! The training configuration, saved as `RUN/config.json`.

use std::fs;
use std::path::{Path, PathBuf};

use dpvo_core::NetSpec;
use serde::{Deserialize, Serialize};

use crate::cli_error::{CliError, CliResult};
use crate::learn::model::ModelInit;

/// Loss weights and parameters.
///
/// Defaults and where they come from:
/// - `photometric` 1.0, `geometry` 0.5, `ssim_alpha` 0.85: SC-SfMLearner
///   (Bian et al. 2019), whose geometry-consistency and occlusion-aware
///   photometric terms the paper builds on;
/// - `smoothness` 0.01: SC-SfMLearner uses 0.1, monodepth2 1e-3. At 0.1 a
///   `tiny` run flattened its depth (the term fell 10× while photometric did
///   not move, 826 steps); at 0.01 depth shows structure after 150 steps;
/// - `cycle_rotation` 1e-3, `cycle_translation` 1e-2: the rotation and
///   translation cycle-consistency weights of Gordon et al. 2019 ("Depth from
///   videos in the wild"), whose normalised form [`crate::learn::loss::cycle_consistency`] uses;
/// - `d_n` 0.15 (in units of `D_diff = |a − b|/(a + b)`, i.e. depths within a
///   factor ≈ 1.35 of each other count as the same surface), `residual_sparsity`
///   0.1 and `residual_smoothness` 0.1: our choice (the paper gives no numbers);
/// - `weight_photo_by_geometry` true: SC-SfMLearner's `1 − D_diff` weighting of
///   the photometric error;
/// - `photometric_blur` [5]: one blurred level, which averages the tunnel's
///   sensor noise (≈ 4 grey levels, as large as its frame-to-frame change)
///   over 25 pixels. [5, 11, 21] (without the gain) ran at about 0.5
///   steps/s against 0.7 for none and gave no better urban validation at 150
///   steps (AbsRel 0.631 against 0.576); [5] with the gain took the tunnel's
///   validation AbsRel from 0.392 to 0.260 at 500 steps. [5, 21] without
///   the occlusion mask, on the full 4513 steps, was worse than [5] without
///   it in both scenes (validation 0.251 / 0.225 against 0.202 / 0.186,
///   `docs/training.md`, section "Ablation of stage 1");
/// - `gain_target` 0.45 (the input normalisation's mean): see the field.
///
/// These defaults are the paper's method. The shipped `models/tiny.dpvo` was
/// trained without the geometry term and without PoseNet's residual field
/// (`models/tiny.recipe.json` and `--ablation no-geometry`; `docs/training.md`,
/// section "Ablation of stage 1", gives the measurements): on the synthetic
/// sequences both cost depth accuracy at every validation up to 3000 steps.
///
/// Every key has a serde default: one absent from an older run directory's
/// `config.json` takes its `LossConfig::default()` value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LossConfig {
    /// Weight of the occlusion-aware photometric loss.
    pub photometric: f32,
    /// Weight of the edge-aware disparity smoothness.
    pub smoothness: f32,
    /// Order of the smoothness's derivatives: 1 ([`crate::learn::loss::smoothness`],
    /// the default) or 2 ([`crate::learn::loss::smoothness_second_order`], zero on
    /// planes). Absent in older run directories: 1.
    pub smoothness_order: u8,
    /// Weight of the scale-aware geometry consistency.
    pub geometry: f32,
    /// Weight of the rotation cycle consistency.
    pub cycle_rotation: f32,
    /// Weight of the translation-field cycle consistency.
    pub cycle_translation: f32,
    /// Weight of the residual-translation sparsity prior.
    pub residual_sparsity: f32,
    /// Weight of the residual-translation smoothness prior.
    pub residual_smoothness: f32,
    /// SSIM share α of the photometric error.
    pub ssim_alpha: f32,
    /// Neighbourhood distance of the occlusion mask (relative, see [`crate::learn::loss::occlusion_mask`]).
    pub d_n: f32,
    /// Apply the occlusion mask (off for the `no-occlusion` ablation).
    pub occlusion_mask: bool,
    /// Weight the photometric error by `1 − D_diff`.
    pub weight_photo_by_geometry: bool,
    /// Box-blur sizes (odd, pixels) of the coarse photometric levels: the
    /// photometric term is the mean over the full-resolution level and one
    /// level per size, each comparing the blurred target with the blurred
    /// source sampled at the same warp. Bilinear sampling gives a warp
    /// gradient only within a pixel of the match, while the motion of a
    /// `tiny` frame reaches 10–30 px (urban, 1.5 m/frame); the blurred levels
    /// widen that basin, as the image pyramids of SfMLearner (Zhou et al.
    /// 2017) do. Empty: full resolution only.
    pub photometric_blur: Vec<usize>,
    /// Mean brightness the loss images of each snippet are scaled to (0: off).
    /// The three frames of a snippet share one gain `g = gain_target /
    /// mean(target frame)`, clamped to `[1, MAX_GAIN]`, applied to the images
    /// the photometric and smoothness terms see (not the network input). The
    /// synthetic tunnel's frames average ≈ 0.17 and its streets ≈ 0.28 (frames
    /// 12/100, 10/200, 22/100, 20/50): a dark snippet's L1 errors are smaller
    /// in proportion, and SSIM's stabilisers `C1`, `C2` weigh more against its
    /// contrast, so without the gain dark snippets count for less in a mixed
    /// batch. A gain shared by the three frames leaves photometric
    /// consistency between them as it was.
    pub gain_target: f32,
    /// Weight of the rotation-equivariance term (needs `rotation_deg > 0`;
    /// see [`crate::learn::loss::rotation_equivariance`]): PoseNet on the snippet
    /// with its source cameras turned by the augmentation's known `R` must
    /// answer `R` composed with its answer on the unturned snippet. 0: off
    /// (the default; absent in older run directories: 0).
    pub rotation_equivariance: f32,
    /// With rotation augmentation: whether the photometric and the other
    /// image terms compare the turned sources (true, the default) or the
    /// sources as filmed (false: the turned ones then reach PoseNet only
    /// through `rotation_equivariance`, whose teacher is the unturned answer
    /// those terms train).
    pub photometric_on_turned: bool,
    /// In the two source-into-target directions, each target pixel's
    /// photometric error is the smaller of the two sources' (monodepth2,
    /// Godard et al. 2019; see [`crate::learn::loss::min_over_sources`]) instead of
    /// each source's counted on its own. The target-into-source directions
    /// have one source each and are unchanged. Off by default (absent in
    /// older run directories: false).
    pub photometric_min_over_sources: bool,
    /// monodepth2's auto-mask ([`crate::learn::loss::auto_mask`]), per direction: a
    /// pixel counts in the photometric term only where the warped source
    /// explains it better than the source as filmed. Judged on the error
    /// before any `1 − D_diff` weighting; with
    /// `photometric_min_over_sources`, applied to each source before the
    /// minimum (monodepth2 compares the two minima, so it also drops a
    /// pixel whose better warp loses to the other source as filmed). Off by
    /// default.
    pub auto_mask: bool,
    /// Decoder levels below full resolution (½, ¼, …; at most 4) that get a
    /// training-only depth head ([`crate::learn::model::DepthNet::with_coarse_heads`]):
    /// each head's depth, bilinearly upsampled to full resolution, goes
    /// through the same photometric and smoothness terms as the exported
    /// head's, and those two terms are the mean over the levels (monodepth2's
    /// multi-scale estimation, Godard et al. 2019: the bilinear sampler's
    /// gradient reaches only a pixel around each match, and a coarse depth
    /// moves whole regions, so large low-texture ones get pulled in from
    /// their textured edges). The geometry and cycle terms stay on the full
    /// resolution. 0: off (the default; absent in older run directories: 0).
    pub coarse_depth_levels: usize,
    /// Weight of the step-length consistency of each snippet's two steps
    /// ([`crate::learn::loss::step_length_consistency`]: PoseNet's `t→p` and
    /// `t→n` translations should be about as long). 0: off (the default;
    /// absent in older run directories: 0).
    pub step_length: f32,
    /// Weight of the constant-velocity consistency of each snippet's two
    /// steps ([`crate::learn::loss::constant_velocity_consistency`]: `t→n`
    /// should be about `−(t→p)`, in length and direction). 0: off (the
    /// default; absent in older run directories: 0).
    pub constant_velocity: f32,
}

/// Largest loss-image gain of [`LossConfig::gain_target`].
pub const MAX_GAIN: f32 = 10.0;

impl Default for LossConfig {
    fn default() -> Self {
        LossConfig {
            photometric: 1.0,
            smoothness: 0.01,
            smoothness_order: 1,
            geometry: 0.5,
            cycle_rotation: 1e-3,
            cycle_translation: 1e-2,
            residual_sparsity: 0.1,
            residual_smoothness: 0.1,
            ssim_alpha: 0.85,
            d_n: 0.15,
            occlusion_mask: true,
            weight_photo_by_geometry: true,
            photometric_blur: vec![5],
            gain_target: 0.45,
            rotation_equivariance: 0.0,
            photometric_on_turned: true,
            photometric_min_over_sources: false,
            auto_mask: false,
            coarse_depth_levels: 0,
            step_length: 0.0,
            constant_velocity: 0.0,
        }
    }
}

/// Everything a run is made of.
///
/// `batch` 4 and `lr` 1e-3 for `tiny` on CPU: the paper trains with batch 8 and
/// 1e-3 on a GPU; on 2 CPU cores a step costs about linearly in the batch, so
/// batch 4 gives twice the updates per hour. The learning rate stays at the
/// paper's 1e-3 rather than the linear scaling rule's 5e-4 for half the
/// batch: lower rates from the first step (3e-4, 1e-4) gave worse validation
/// depth over 2000 steps (`docs/training.md`, section "The learning rate").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Networks (the core's spec through its `serde` feature; validated by
    /// [`TrainConfig::net_spec`]).
    pub spec: NetSpec,
    /// Dataset root (KITTI layout).
    pub data: PathBuf,
    /// Training sequences.
    pub sequences: Vec<String>,
    /// Validation sequences (held out).
    pub val_sequences: Vec<String>,
    /// Snippets per step.
    pub batch: usize,
    /// Adam learning rate at step 0 (see [`TrainConfig::lr_at`]).
    pub lr: f64,
    /// Steps at which the learning rate is multiplied by `lr_gamma`, in
    /// increasing order (monodepth2's step schedule; empty: constant). The
    /// rate depends on the step alone, so `--resume` continues on the same
    /// schedule. Absent in older run directories: empty.
    #[serde(default)]
    pub lr_milestones: Vec<u64>,
    /// Factor applied at each of `lr_milestones` (default 0.1; absent in older
    /// run directories: 0.1).
    #[serde(default = "tenth")]
    pub lr_gamma: f64,
    /// Adam β1.
    pub beta1: f32,
    /// Adam β2.
    pub beta2: f32,
    /// Adam ε.
    pub adam_eps: f32,
    /// Seed of the initial weights, the data order and the augmentation.
    pub seed: u64,
    /// Frame distance inside a snippet `[i − s, i, i + s]`.
    pub snippet_stride: usize,
    /// Probability of flipping a snippet horizontally.
    pub flip_prob: f64,
    /// Brightness factor range: network inputs × U(1 − b, 1 + b), clamped to [0, 1].
    pub brightness: f64,
    /// Rotation augmentation: the largest yaw (degrees) by which each source
    /// frame's camera is turned (pitch and roll a third of it; 0: off; see
    /// [`super::rotation_aug`]). Default 0; absent in older run directories: 0.
    #[serde(default)]
    pub rotation_deg: f64,
    /// With rotation augmentation: the share of samples whose sources are
    /// turned; the others keep their sources as filmed (turns of 0). Default
    /// 1; absent in older run directories: 1.
    #[serde(default = "all_samples")]
    pub rotation_share: f64,
    /// Train PoseNet only: DepthNet is frozen (`Module::freeze`: its weights
    /// and its batch-norm running statistics stay as they are, and batch norm
    /// normalises with the running statistics). For a second stage that
    /// teaches an already trained PoseNet something new (rotation
    /// augmentation) without disturbing a good depth network. Default false;
    /// absent in older run directories: false.
    #[serde(default)]
    pub freeze_depth: bool,
    /// Pose inference averages PoseNet on each snippet and on its left-right
    /// mirror image (mirrored back): validation measures the trajectory that
    /// way, and `dpvo export` sets the flash image's mirror-average flag, so
    /// the core runs what was validated. Default false; absent in older run
    /// directories: false.
    #[serde(default)]
    pub pose_mirror_average: bool,
    /// Losses.
    pub loss: LossConfig,
    /// How the heads start (see [`ModelInit`]); it shapes only a fresh run's
    /// weights, since `--resume` and `--continue-from` load theirs from the
    /// checkpoint. Absent in older run directories: `ModelInit::default()`.
    #[serde(default)]
    pub init: ModelInit,
    /// Steps between checkpoints.
    pub checkpoint_every: u64,
    /// Keep every checkpoint as `RUN/checkpoints/step-NNNNNN.bin` (for
    /// `dpvo average`), not only the latest. Default false; absent in older
    /// run directories: false.
    #[serde(default)]
    pub keep_checkpoints: bool,
    /// Steps between validations (0: only at the end).
    pub val_every: u64,
    /// Most frames per validation sequence used for depth metrics.
    pub val_depth_frames: usize,
    /// The ablation this run is (`none`, `no-occlusion`, `no-geometry`, `no-de`).
    pub ablation: String,
    /// Compute device (`flex`, or `wgpu` / `cuda` when built with those features).
    pub device: String,
}

fn all_samples() -> f64 {
    1.0
}

fn tenth() -> f64 {
    0.1
}

impl TrainConfig {
    /// The network spec, validated.
    pub fn net_spec(&self) -> Result<NetSpec, String> {
        self.spec.validate().map_err(|e| format!("invalid network spec: {e:?}"))?;
        Ok(self.spec)
    }

    /// A configuration with the documented defaults for `spec` and `data`.
    pub fn new(spec: &NetSpec, data: PathBuf, sequences: Vec<String>) -> TrainConfig {
        TrainConfig {
            spec: *spec,
            data,
            sequences,
            val_sequences: Vec::new(),
            batch: 4,
            lr: 1e-3,
            lr_milestones: Vec::new(),
            lr_gamma: tenth(),
            beta1: 0.9,
            beta2: 0.999,
            adam_eps: 1e-8,
            seed: 1,
            snippet_stride: 1,
            flip_prob: 0.5,
            brightness: 0.2,
            rotation_deg: 0.0,
            rotation_share: 1.0,
            freeze_depth: false,
            pose_mirror_average: false,
            loss: LossConfig::default(),
            init: ModelInit::default(),
            checkpoint_every: 200,
            keep_checkpoints: false,
            val_every: 500,
            val_depth_frames: 60,
            ablation: "none".to_string(),
            device: "flex".to_string(),
        }
    }

    /// Every key checked as its flag is, and the spec by
    /// [`TrainConfig::net_spec`]: the validated spec, or what is wrong,
    /// naming the key.
    pub fn validate(&self) -> Result<NetSpec, String> {
        let spec = self.net_spec()?;
        let positive = |key: &str, v: f64| if v.is_finite() && v > 0.0 { Ok(()) } else { Err(format!("{key} {v}: must be positive")) };
        let unit = |key: &str, v: f64| if (0.0..=1.0).contains(&v) { Ok(()) } else { Err(format!("{key} {v}: must be between 0 and 1")) };
        positive("lr", self.lr)?;
        positive("lr_gamma", self.lr_gamma)?;
        if self.lr_milestones.windows(2).any(|w| w[0] >= w[1]) {
            return Err(format!("lr_milestones {:?}: must be increasing", self.lr_milestones));
        }
        if self.batch == 0 {
            return Err("batch 0: must be at least 1".into());
        }
        if self.snippet_stride == 0 {
            return Err("snippet_stride 0: must be at least 1".into());
        }
        if !(0.0..1.0).contains(&self.beta1) || !(0.0..1.0).contains(&self.beta2) {
            return Err(format!("beta1 {} / beta2 {}: must be in [0, 1)", self.beta1, self.beta2));
        }
        positive("adam_eps", f64::from(self.adam_eps))?;
        unit("flip_prob", self.flip_prob)?;
        unit("brightness", self.brightness)?;
        unit("rotation_share", self.rotation_share)?;
        if !(0.0..=30.0).contains(&self.rotation_deg) {
            return Err(format!("rotation_deg {}: must be between 0 and 30 degrees", self.rotation_deg));
        }
        let l = &self.loss;
        for (key, w) in [
            ("loss.photometric", l.photometric),
            ("loss.smoothness", l.smoothness),
            ("loss.geometry", l.geometry),
            ("loss.cycle_rotation", l.cycle_rotation),
            ("loss.cycle_translation", l.cycle_translation),
            ("loss.residual_sparsity", l.residual_sparsity),
            ("loss.residual_smoothness", l.residual_smoothness),
            ("loss.rotation_equivariance", l.rotation_equivariance),
            ("loss.step_length", l.step_length),
            ("loss.constant_velocity", l.constant_velocity),
            ("loss.d_n", l.d_n),
            ("loss.gain_target", l.gain_target),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(format!("{key} {w}: must be a finite number, 0 or more"));
            }
        }
        unit("loss.ssim_alpha", f64::from(l.ssim_alpha))?;
        if !(1..=2).contains(&l.smoothness_order) {
            return Err(format!("loss.smoothness_order {}: must be 1 or 2", l.smoothness_order));
        }
        if l.coarse_depth_levels > 4 {
            return Err(format!("loss.coarse_depth_levels {}: at most 4", l.coarse_depth_levels));
        }
        if let Some(k) = l.photometric_blur.iter().find(|&&k| k % 2 == 0 || k >= spec.height.min(spec.width) as usize) {
            return Err(format!("loss.photometric_blur: {k} must be odd and smaller than the image ({}x{})", spec.width, spec.height));
        }
        Ok(spec)
    }

    /// The learning rate of step `step`: `lr × lr_gamma^k`, `k` the number of
    /// milestones at or before `step`.
    pub fn lr_at(&self, step: u64) -> f64 {
        let k = self.lr_milestones.iter().filter(|&&m| m <= step).count();
        self.lr * self.lr_gamma.powi(k as i32)
    }

    /// Applies an ablation: `no-occlusion` (no occlusion mask), `no-geometry`
    /// (no geometry-consistency term and no `1 − D_diff` weighting), `no-de`
    /// (networks without DE modules).
    pub fn apply_ablation(&mut self, name: &str) -> Result<(), String> {
        match name {
            "none" => {}
            "no-occlusion" => self.loss.occlusion_mask = false,
            "no-geometry" => {
                self.loss.geometry = 0.0;
                self.loss.weight_photo_by_geometry = false;
            }
            "no-de" => self.spec.de_modules = false,
            other => return Err(format!("unknown ablation {other:?} (expected no-occlusion, no-geometry or no-de)")),
        }
        self.ablation = name.to_string();
        Ok(())
    }
}

/// Overlays the JSON object `over` on `base`, key by key (nested objects
/// merge); a key `base` does not have is refused, named by its dotted path.
fn overlay(base: &mut serde_json::Value, over: serde_json::Value, prefix: &str) -> Result<(), String> {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                let path = format!("{prefix}{k}");
                let slot = b.get_mut(&k).ok_or_else(|| path.clone())?;
                overlay(slot, v, &format!("{path}."))?;
            }
            Ok(())
        }
        (slot, v) => {
            *slot = v;
            Ok(())
        }
    }
}

/// `config` with the overrides of the JSON file `path` ([`apply_config_text`]).
pub fn apply_config_file(config: TrainConfig, path: &Path) -> CliResult<TrainConfig> {
    let text = fs::read_to_string(path).map_err(|e| CliError::input(path, format!("cannot read the config file: {e}")))?;
    apply_config_text(config, path, &text)
}

/// `config` with the overrides of `text`, a JSON object of config keys read
/// from `path` (named in errors): unknown keys are refused, and the result is
/// validated as the command-line flags are ([`TrainConfig::validate`]).
pub fn apply_config_text(config: TrainConfig, path: &Path, text: &str) -> CliResult<TrainConfig> {
    let over: serde_json::Value = serde_json::from_str(text).map_err(|e| CliError::input(path, e))?;
    if !over.is_object() {
        return Err(CliError::input(path, "expected a JSON object of config keys"));
    }
    let mut base = serde_json::to_value(&config).map_err(|e| CliError::Internal(e.into()))?;
    overlay(&mut base, over, "").map_err(|k| CliError::input(path, format!("unknown config key {k:?}")))?;
    let config: TrainConfig = serde_json::from_value(base).map_err(|e| CliError::input(path, e))?;
    config.validate().map_err(|e| CliError::input(path, e))?;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use dpvo_core::spec::Preset;

    use super::*;

    /// The shipped run's `config.json` reads into the core's spec (the tiny
    /// preset without the residual field) and writes its `spec` back key for
    /// key, so run directories saved before and after read the same.
    #[test]
    fn shipped_config_spec_round_trips() {
        let text = include_str!("../../../../models/tiny.config.json");
        let value: serde_json::Value = serde_json::from_str(text).unwrap();
        let config: TrainConfig = serde_json::from_value(value.clone()).unwrap();
        let want = NetSpec { residual_field: false, ..NetSpec::preset(Preset::Tiny) };
        assert_eq!(config.net_spec().unwrap(), want);
        // Through text, as config.json is written (f32 in its shortest form).
        let written: serde_json::Value = serde_json::from_str(&serde_json::to_string(&config.spec).unwrap()).unwrap();
        assert_eq!(written, value["spec"]);
    }

    /// A misspelt preset or upsample mode, or a key the spec does not have,
    /// is refused with its name, not read as something else.
    #[test]
    fn unknown_spec_names_are_refused() {
        let spec = serde_json::to_value(NetSpec::preset(Preset::Tiny)).unwrap();
        for (key, bad) in [("preset", "tinny"), ("upsample", "bicubic"), ("no_such_key", "1")] {
            let mut v = spec.clone();
            v[key] = serde_json::Value::String(bad.into());
            let e = serde_json::from_value::<NetSpec>(v).unwrap_err().to_string();
            assert!(e.contains(if key == "no_such_key" { key } else { bad }), "{key}: {e}");
        }
    }

    /// A config file's keys are held to the same rules as the flags: each bad
    /// value is refused naming the file and the key; the defaults pass.
    #[test]
    fn config_file_values_are_validated() {
        let dir = tempfile::tempdir().unwrap();
        let base = TrainConfig::new(&NetSpec::preset(Preset::Tiny), PathBuf::from("d"), vec!["00".into()]);
        assert!(base.validate().is_ok());
        let cases = [
            (r#"{"lr": -1}"#, "lr"),
            (r#"{"lr": 0}"#, "lr"),
            (r#"{"lr_gamma": 0}"#, "lr_gamma"),
            (r#"{"batch": 0}"#, "batch"),
            (r#"{"flip_prob": 2}"#, "flip_prob"),
            (r#"{"rotation_deg": 200}"#, "rotation_deg"),
            (r#"{"loss": {"ssim_alpha": 5}}"#, "loss.ssim_alpha"),
            (r#"{"loss": {"smoothness": -0.1}}"#, "loss.smoothness"),
            (r#"{"loss": {"geometry": -2}}"#, "loss.geometry"),
            (r#"{"lr_milestones": [5, 3]}"#, "lr_milestones"),
        ];
        for (json, key) in cases {
            let p = dir.path().join("bad.json");
            std::fs::write(&p, json).unwrap();
            let e = apply_config_file(base.clone(), &p).unwrap_err();
            assert_eq!(e.exit_code(), 2, "{json}");
            let msg = e.to_string();
            assert!(msg.contains("bad.json") && msg.contains(key), "{json}: {msg}");
        }
        let p = dir.path().join("good.json");
        std::fs::write(&p, r#"{"lr": 3e-4, "loss": {"ssim_alpha": 0.85}}"#).unwrap();
        assert_eq!(apply_config_file(base, &p).unwrap().lr, 3e-4);
    }

    /// A spec that deserialises but breaks the core's rules fails `net_spec`.
    #[test]
    fn net_spec_validates() {
        let mut config = TrainConfig::new(&NetSpec::preset(Preset::Tiny), PathBuf::from("d"), vec!["00".into()]);
        config.spec.width = 100;
        assert!(config.net_spec().unwrap_err().contains("multiples of 32"));
    }
}
