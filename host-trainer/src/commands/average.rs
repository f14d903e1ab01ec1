//! `dpvo average`: the mean of the weights of a run's kept checkpoints
//! (`dpvo train --keep-checkpoints`), written as a run directory that
//! `dpvo export`, `dpvo check` and `dpvo train --continue-from` take.
//!
//! Why: at the `tiny` recipe's rate, one run's validation AbsRel moves by up
//! to 0.1 from one checkpoint to the next (docs/training.md, section
//! "Run-to-run spread"), the mark of weights that wander around a minimum
//! rather than settle in it. Their mean is meant to lie nearer its centre
//! (Izmailov et al., 2018, "Averaging weights leads to wider optima and better
//! generalization"), at no training cost. Measured on two `tiny` runs
//! (docs/training.md, section "Checkpoint weight averaging"): the mean beat
//! the last checkpoint in one and lost in the other; against the validated
//! `best/` it lost everywhere but on one run's streets.
//!
//! Every float tensor of both networks is averaged, batch norm's running
//! mean and variance included. The mean of running statistics is not the
//! statistics of the mean network, so validate the result
//! (`dpvo train --continue-from AVG --steps S` with the run's data flags, S
//! its step: no step is trained, it only validates). On one run here,
//! re-estimating them (the same continuation with `lr` 0 for 100 steps)
//! moved validation AbsRel by at most 0.003.
//!
//! `AVG/` holds the run's `config.json`, `checkpoint.bin` (the mean weights,
//! with the step and Adam's state of the last averaged checkpoint, so that a
//! continuation goes on from there) and `average.json` (which checkpoints).

use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use clap::Args;
use serde::Serialize;

use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};
use crate::learn::train::checkpoint;
use crate::learn::train::{load_checkpoint, read_run_config};

/// Every float tensor of a module, in visiting order: `(dims, values)`.
#[derive(Default)]
struct Collect {
    tensors: Vec<(Vec<usize>, Vec<f32>)>,
    error: Option<String>,
}

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.val();
        let dims = t.dims().to_vec();
        match t.into_data().try_into_vec_as::<f32>() {
            Ok(v) => self.tensors.push((dims, v)),
            Err(e) => self.error = Some(format!("{e:?}")),
        }
    }
}

/// Replaces every float tensor, in visiting order, by the next of `values`.
struct Replace {
    values: std::vec::IntoIter<(Vec<usize>, Vec<f32>)>,
}

impl ModuleMapper for Replace {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        // `mean` checked that there is one tensor of these dims per parameter.
        let Some((dims, v)) = self.values.next() else { return param };
        param.map(|t| Tensor::from_data(TensorData::new(v, dims), &t.device()))
    }
}

/// Every float tensor of `module` (parameters and batch norm's running
/// statistics), in Burn's visiting order: `(dims, values)`.
pub fn float_tensors<M: Module>(module: &M) -> Result<Vec<(Vec<usize>, Vec<f32>)>, String> {
    let mut c = Collect::default();
    module.visit(&mut c);
    c.error.map_or(Ok(c.tensors), Err)
}

/// The running sum of the float tensors of modules of one architecture,
/// in f64, so that `average_run` holds one checkpoint's networks at a time
/// rather than all of them (`tiny`'s float tensors are about 4 MB, `paper`'s
/// many times that).
struct RunningSum {
    /// `(dims, sum)` per tensor, in visiting order.
    sums: Vec<(Vec<usize>, Vec<f64>)>,
    /// Modules added.
    count: usize,
}

impl RunningSum {
    fn new() -> Self {
        RunningSum { sums: Vec::new(), count: 0 }
    }

    /// Adds `module`; an error names it (0-based) if its tensors differ in
    /// number or dims from the first module's.
    fn add<M: Module>(&mut self, module: &M) -> Result<(), String> {
        let t = float_tensors(module)?;
        if self.count == 0 {
            self.sums = t.into_iter().map(|(dims, v)| (dims, v.into_iter().map(f64::from).collect())).collect();
        } else {
            let same = t.len() == self.sums.len() && t.iter().zip(&self.sums).all(|(a, b)| a.0 == b.0);
            if !same {
                return Err(format!("module {} has other tensors than module 0", self.count));
            }
            for ((_, s), (_, v)) in self.sums.iter_mut().zip(&t) {
                s.iter_mut().zip(v).for_each(|(s, &x)| *s += f64::from(x));
            }
        }
        self.count += 1;
        Ok(())
    }

    /// `template` with every float tensor replaced by the mean, rounded to
    /// f32 once; `template` must be of the added modules' architecture.
    fn mean_into<M: Module>(self, template: M) -> Result<M, String> {
        if self.count == 0 {
            return Err("nothing to average".into());
        }
        let n = self.count as f64;
        let values: Vec<(Vec<usize>, Vec<f32>)> =
            self.sums.into_iter().map(|(dims, s)| (dims, s.into_iter().map(|x| (x / n) as f32).collect())).collect();
        Ok(template.map(&mut Replace { values: values.into_iter() }))
    }
}

/// The module whose every float tensor is the mean of `modules`' (all of
/// one architecture); an error names the first module that differs.
pub fn mean<M: Module>(modules: Vec<M>) -> Result<M, String> {
    let mut sum = RunningSum::new();
    for m in &modules {
        sum.add(m)?;
    }
    let first = modules.into_iter().next().ok_or("nothing to average")?;
    sum.mean_into(first)
}

/// `AVG/average.json`.
#[derive(Debug, Clone, Serialize)]
pub struct AverageReport {
    /// The run whose checkpoints were averaged.
    pub run: String,
    /// The averaged checkpoints' steps.
    pub steps: Vec<u64>,
    /// The output run directory.
    pub out: String,
}

/// Averages the kept checkpoints of `run` with steps in `from..=to` into
/// the run directory `out` (see the module doc). Fails, with nothing
/// written, if `out` holds a run, `run` keeps no checkpoint in the range,
/// or one of them does not load.
pub fn average_run(run: &Path, from: u64, to: u64, out: &Path) -> CliResult<AverageReport> {
    if out.join("checkpoint.bin").exists() {
        return Err(CliError::input(out, "already holds a run (checkpoint.bin); choose another --out"));
    }
    let (config, spec) = read_run_config(run)?;
    let kept_dir = run.join(checkpoint::KEPT_DIR);
    let all = checkpoint::kept(run).map_err(|e| CliError::input(&kept_dir, format!("cannot list: {e}")))?;
    let chosen: Vec<(u64, PathBuf)> = all.iter().filter(|(s, _)| (from..=to).contains(s)).cloned().collect();
    if chosen.is_empty() {
        let have: Vec<u64> = all.iter().map(|(s, _)| *s).collect();
        let why = if have.is_empty() {
            "no kept checkpoints (train with --keep-checkpoints)".to_string()
        } else {
            format!("no kept checkpoint with a step in {from}..={to} (kept: {have:?})")
        };
        return Err(CliError::input(&kept_dir, why));
    }
    let device = Device::flex();
    let mut sum = RunningSum::new();
    let mut last = None;
    for (step, path) in &chosen {
        let (state, nets, opt) = load_checkpoint(&config, &spec, path, &device)?;
        if state.step != *step {
            return Err(CliError::input(path, format!("holds step {}, its name says {step}", state.step)));
        }
        sum.add(&nets).map_err(|e| CliError::input(path, e))?;
        last = Some((state, nets, opt));
    }
    let (state, template, opt) = last.expect("at least one checkpoint");
    let mean_nets = sum.mean_into(template).map_err(|e| CliError::input(&kept_dir, e))?;
    let model = mean_nets.into_record().into_bytes().map_err(|e| CliError::Internal(anyhow::anyhow!("{e:?}")))?;
    let bytes = checkpoint::encode(&state, &model, &opt).map_err(|e| CliError::Internal(e.into()))?;
    let report =
        AverageReport { run: run.display().to_string(), steps: chosen.iter().map(|(s, _)| *s).collect(), out: out.display().to_string() };
    let json = serde_json::to_string_pretty(&report).map_err(|e| CliError::Internal(e.into()))?;
    // The checkpoint goes last: until it is in place, `out` holds no run.
    let config_json = serde_json::to_string_pretty(&config).map_err(|e| CliError::Internal(e.into()))?;
    write_atomic(&out.join("config.json"), config_json.as_bytes()).map_err(|e| CliError::input(out, format!("{e:#}")))?;
    write_atomic(&out.join("average.json"), json.as_bytes()).map_err(|e| CliError::input(out, format!("{e:#}")))?;
    write_atomic(&out.join("checkpoint.bin"), &bytes).map_err(|e| CliError::input(out, format!("{e:#}")))?;
    Ok(report)
}

/// `dpvo average` arguments.
#[derive(Debug, Clone, Args)]
pub struct AverageArgs {
    /// Run directory trained with --keep-checkpoints (its checkpoints are
    /// in RUN/checkpoints/step-NNNNNN.bin).
    #[arg(long)]
    pub run: PathBuf,
    /// First step to average [default: the first kept checkpoint].
    #[arg(long)]
    pub from_step: Option<u64>,
    /// Last step to average [default: the last kept checkpoint].
    #[arg(long)]
    pub to_step: Option<u64>,
    /// Output run directory: config.json, checkpoint.bin (the mean weights,
    /// the last averaged step and its Adam state), average.json. Validate it
    /// with `dpvo train --continue-from AVG --steps STEP`, which trains no
    /// step; export it with `dpvo export --run AVG`.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// `dpvo average`.
pub fn run(args: &AverageArgs) -> CliResult {
    let (from, to) = (args.from_step.unwrap_or(0), args.to_step.unwrap_or(u64::MAX));
    if from > to {
        return Err(CliError::usage(format!("--from-step {from} is after --to-step {to}")));
    }
    let r = average_run(&args.run, from, to, &args.out)?;
    if args.json {
        println!("{}", serde_json::to_string(&r).map_err(|e| CliError::Internal(e.into()))?);
    } else {
        eprintln!("dpvo average: {} checkpoints of {} (steps {:?}) → {}", r.steps.len(), r.run, r.steps, r.out);
    }
    Ok(())
}
