//! The network spec (docs/design.md §3): plain `Copy` data shared by the core and
//! the host, written into every flash image.
//!
//! Both nets work on `width × height` inputs (pixels), which must be multiples
//! of 32 because the encoders downsample five times by 2.
//!
//! With the `serde` feature (`no_std`-compatible) the spec serialises as the
//! trainer's `config.json` writes it: enums by their lowercase names
//! (`"tiny"`, `"bilinear"`), `rotation` left out (it has one value). A
//! deserialised spec is not yet validated: call [`NetSpec::validate`].

use crate::error::{Error, Result};

/// Named size presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "lowercase"))]
pub enum Preset {
    /// The paper's network, for GPU training (416×256).
    Paper,
    /// Edge computers (416×128).
    Edge,
    /// CPU training, tests and the shipped demo model (192×64).
    Tiny,
    /// Anything else (built by hand, e.g. small test networks).
    Custom,
}

impl Preset {
    /// The preset's name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Edge => "edge",
            Preset::Tiny => "tiny",
            Preset::Custom => "custom",
        }
    }

    /// Parses `paper`, `edge`, `tiny`.
    pub fn from_name(name: &str) -> Option<Preset> {
        match name {
            "paper" => Some(Preset::Paper),
            "edge" => Some(Preset::Edge),
            "tiny" => Some(Preset::Tiny),
            _ => None,
        }
    }

    fn code(self) -> u8 {
        match self {
            Preset::Paper => 0,
            Preset::Edge => 1,
            Preset::Tiny => 2,
            Preset::Custom => 255,
        }
    }

    fn from_code(c: u8) -> Result<Preset> {
        match c {
            0 => Ok(Preset::Paper),
            1 => Ok(Preset::Edge),
            2 => Ok(Preset::Tiny),
            255 => Ok(Preset::Custom),
            _ => Err(Error::BadSpec("preset")),
        }
    }
}

/// How PoseNet's rotation output is to be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RotationParam {
    /// An so(3) rotation vector: axis × angle, radians.
    #[default]
    AxisAngle,
}

/// Upsampling used by the decoders (always by 2 in each axis).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "lowercase"))]
pub enum UpsampleMode {
    /// Nearest neighbour: output (y, x) reads input (y/2, x/2), floor.
    Nearest,
    /// Bilinear with half-pixel centres (ONNX `half_pixel`, PyTorch `align_corners=False`).
    Bilinear,
}

/// The complete description of both networks.
///
/// Depth: `z = softplus(ℓ) · depth_scale + depth_offset` (network units; one
/// unknown global scale, as in every monocular method). Input pixels are
/// normalised as `(u8 / 255 − input_mean) / input_std`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(deny_unknown_fields))]
pub struct NetSpec {
    /// Which preset this came from.
    pub preset: Preset,
    /// Input width, pixels (multiple of 32).
    pub width: u16,
    /// Input height, pixels (multiple of 32).
    pub height: u16,
    /// DepthNet encoder widths: stem, then ResNet-18 stages 1–4.
    pub enc_widths: [u16; 5],
    /// DepthNet decoder widths at 1/1, 1/2, 1/4, 1/8, 1/16 resolution.
    pub dec_widths: [u16; 5],
    /// PoseNet encoder widths at 1/2 … 1/32 resolution.
    pub pose_widths: [u16; 5],
    /// PoseNet residual-field decoder widths at 1/1 … 1/16 resolution.
    pub pose_dec_widths: [u16; 5],
    /// DE channel-attention reduction ratio r (hidden = max(C / r, de_min_hidden)).
    pub de_reduction: u8,
    /// Minimum hidden units of the DE channel-attention MLP.
    pub de_min_hidden: u8,
    /// Whether the DE modules are present (off only for ablations).
    pub de_modules: bool,
    /// Whether PoseNet carries the residual translation decoder.
    pub residual_field: bool,
    /// Decoder upsampling.
    pub upsample: UpsampleMode,
    /// Rotation parameterisation of PoseNet's r0.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub rotation: RotationParam,
    /// Scale applied to softplus(ℓ).
    pub depth_scale: f32,
    /// Offset added after scaling (keeps depth away from 0).
    pub depth_offset: f32,
    /// Input normalisation mean (applied to u8/255, all channels).
    pub input_mean: f32,
    /// Input normalisation standard deviation.
    pub input_std: f32,
}

/// Bytes a spec takes in the flash-image header.
pub const SPEC_BYTES: usize = 80;

impl NetSpec {
    /// The spec of a preset (`Custom` gives `tiny`'s numbers).
    pub const fn preset(p: Preset) -> NetSpec {
        let (w, h, enc, dec, pose, pose_dec) = match p {
            Preset::Paper => (416, 256, [64, 64, 128, 256, 512], [16, 32, 64, 128, 256], [32, 64, 128, 256, 256], [16, 32, 64, 128, 256]),
            Preset::Edge => (416, 128, [32, 32, 64, 128, 256], [16, 16, 32, 64, 128], [16, 32, 64, 128, 128], [8, 16, 32, 64, 128]),
            Preset::Tiny | Preset::Custom => (192, 64, [16, 16, 32, 64, 128], [8, 8, 16, 32, 64], [16, 16, 32, 64, 64], [8, 8, 16, 32, 64]),
        };
        NetSpec {
            preset: p,
            width: w,
            height: h,
            enc_widths: enc,
            dec_widths: dec,
            pose_widths: pose,
            pose_dec_widths: pose_dec,
            de_reduction: 16,
            de_min_hidden: 4,
            de_modules: true,
            residual_field: true,
            upsample: UpsampleMode::Nearest,
            rotation: RotationParam::AxisAngle,
            depth_scale: 1.0,
            depth_offset: 0.01,
            input_mean: 0.45,
            input_std: 0.225,
        }
    }

    /// The same spec at another input size (multiples of 32).
    pub const fn with_size(mut self, width: u16, height: u16) -> NetSpec {
        self.width = width;
        self.height = height;
        self
    }

    /// Hidden units of a DE module on `c` channels.
    pub fn de_hidden(&self, c: u16) -> u16 {
        let r = self.de_reduction.max(1) as u16;
        (c / r).max(self.de_min_hidden as u16).max(1)
    }

    /// Checks every field; the core relies on this before planning.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width % 32 != 0 || self.height % 32 != 0 {
            return Err(Error::BadSpec("width and height must be non-zero multiples of 32"));
        }
        if self.width > 4096 || self.height > 4096 {
            return Err(Error::BadSpec("width and height must be at most 4096"));
        }
        let all = [self.enc_widths, self.dec_widths, self.pose_widths, self.pose_dec_widths];
        for widths in all {
            if widths.iter().any(|&c| c == 0 || c > 2048) {
                return Err(Error::BadSpec("channel widths must be in 1..=2048"));
            }
        }
        if self.de_reduction == 0 {
            return Err(Error::BadSpec("de_reduction must be at least 1"));
        }
        // Ranges far wider than any trained network's (1, 0.01, 0.45, 0.225
        // by default) and narrow enough that no product overflows f32.
        if !(1e-4..=1e4).contains(&self.depth_scale) || !(1e-3..=1e3).contains(&self.input_std) {
            return Err(Error::BadSpec("depth_scale must be in [1e-4, 1e4] and input_std in [1e-3, 1e3]"));
        }
        if !(0.0..=1e4).contains(&self.depth_offset) {
            return Err(Error::BadSpec("depth_offset must be in [0, 1e4]"));
        }
        if !(-1e3..=1e3).contains(&self.input_mean) {
            return Err(Error::BadSpec("input_mean must be in [-1e3, 1e3]"));
        }
        Ok(())
    }

    /// Writes the spec into its fixed 80-byte little-endian form.
    pub fn encode(&self, out: &mut [u8; SPEC_BYTES]) {
        *out = [0; SPEC_BYTES];
        out[0] = self.preset.code();
        out[1] = match self.rotation {
            RotationParam::AxisAngle => 0,
        };
        out[2] = match self.upsample {
            UpsampleMode::Nearest => 0,
            UpsampleMode::Bilinear => 1,
        };
        out[3] = (self.de_modules as u8) | ((self.residual_field as u8) << 1);
        out[4..6].copy_from_slice(&self.width.to_le_bytes());
        out[6..8].copy_from_slice(&self.height.to_le_bytes());
        let mut at = 8;
        for widths in [self.enc_widths, self.dec_widths, self.pose_widths, self.pose_dec_widths] {
            for c in widths {
                out[at..at + 2].copy_from_slice(&c.to_le_bytes());
                at += 2;
            }
        }
        // at == 48
        out[48] = self.de_reduction;
        out[49] = self.de_min_hidden;
        let floats = [self.depth_scale, self.depth_offset, self.input_mean, self.input_std];
        for (i, v) in floats.iter().enumerate() {
            out[52 + 4 * i..56 + 4 * i].copy_from_slice(&v.to_le_bytes());
        }
    }

    /// Reads and validates a spec from its 80-byte form.
    pub fn decode(b: &[u8; SPEC_BYTES]) -> Result<NetSpec> {
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        let f32_at = |i: usize| f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let widths = |start: usize| {
            let mut w = [0u16; 5];
            for (k, c) in w.iter_mut().enumerate() {
                *c = u16_at(start + 2 * k);
            }
            w
        };
        if b[1] != 0 {
            return Err(Error::BadSpec("rotation parameterisation"));
        }
        let upsample = match b[2] {
            0 => UpsampleMode::Nearest,
            1 => UpsampleMode::Bilinear,
            _ => return Err(Error::BadSpec("upsample mode")),
        };
        if b[3] & !3 != 0 {
            return Err(Error::BadSpec("flags"));
        }
        if b[50..52].iter().chain(&b[68..]).any(|&x| x != 0) {
            return Err(Error::BadSpec("reserved bytes must be zero"));
        }
        let spec = NetSpec {
            preset: Preset::from_code(b[0])?,
            rotation: RotationParam::AxisAngle,
            upsample,
            de_modules: b[3] & 1 != 0,
            residual_field: b[3] & 2 != 0,
            width: u16_at(4),
            height: u16_at(6),
            enc_widths: widths(8),
            dec_widths: widths(18),
            pose_widths: widths(28),
            pose_dec_widths: widths(38),
            de_reduction: b[48],
            de_min_hidden: b[49],
            depth_scale: f32_at(52),
            depth_offset: f32_at(56),
            input_mean: f32_at(60),
            input_std: f32_at(64),
        };
        spec.validate()?;
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip() {
        for p in [Preset::Paper, Preset::Edge, Preset::Tiny] {
            let s = NetSpec::preset(p);
            s.validate().unwrap();
            let mut b = [0u8; SPEC_BYTES];
            s.encode(&mut b);
            assert_eq!(NetSpec::decode(&b).unwrap(), s);
        }
    }

    #[test]
    fn rejects_sizes_not_multiple_of_32() {
        let s = NetSpec::preset(Preset::Tiny).with_size(100, 64);
        assert_eq!(s.validate(), Err(Error::BadSpec("width and height must be non-zero multiples of 32")));
    }
}
