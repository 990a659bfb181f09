//! Choosing the device and precision in one place, and saying what libtorch can use.

use std::path::PathBuf;

use tch::{Device, Kind};

use crate::error::{Error, Result};

/// Floating-point precision of the networks' weights and activations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// 32-bit float: the reference's numbers, and the only choice on CPU.
    F32,
    /// 16-bit float (GPU).
    F16,
    /// bfloat16 (GPU).
    Bf16,
}

impl Precision {
    /// The tensor kind.
    pub fn kind(self) -> Kind {
        match self {
            Precision::F32 => Kind::Float,
            Precision::F16 => Kind::Half,
            Precision::Bf16 => Kind::BFloat16,
        }
    }

    /// Parses `f32`, `f16`/`fp16`, `bf16`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "f32" | "fp32" | "float32" => Ok(Precision::F32),
            "f16" | "fp16" | "float16" => Ok(Precision::F16),
            "bf16" | "bfloat16" => Ok(Precision::Bf16),
            _ => Err(Error::Input(format!(
                "unknown precision '{s}': use f32, f16 or bf16"
            ))),
        }
    }
}

/// Parses `cpu`, `cuda`, `cuda:N` or `auto` (the first GPU when there is one), and checks that
/// the device exists.
pub fn parse_device(s: &str) -> Result<Device> {
    let gpus = tch::Cuda::device_count();
    let device = match s {
        "auto" => Device::cuda_if_available(),
        "cpu" => Device::Cpu,
        "cuda" | "gpu" => Device::Cuda(0),
        other => match other
            .strip_prefix("cuda:")
            .and_then(|n| n.parse::<usize>().ok())
        {
            Some(n) => Device::Cuda(n),
            None => {
                return Err(Error::Input(format!(
                    "unknown device '{other}': use cpu, cuda, cuda:N or auto"
                )))
            }
        },
    };
    if let Device::Cuda(n) = device {
        if n as i64 >= gpus {
            return Err(Error::Input(format!(
                "device cuda:{n} asked for, but libtorch sees {gpus} CUDA device(s){}",
                if gpus == 0 {
                    " (a CPU-only libtorch, no driver, or libtorch_cuda not linked); use --device cpu"
                } else {
                    ""
                }
            )));
        }
    }
    Ok(device)
}

/// Checks that `precision` can run on `device`: half precisions only on a GPU, where libtorch
/// has fast kernels for them.
pub fn check_precision(device: Device, precision: Precision) -> Result<()> {
    if device == Device::Cpu && precision != Precision::F32 {
        return Err(Error::Input(format!(
            "{precision:?} on the CPU is not supported (slow and inexact there); use f32 or a GPU"
        )));
    }
    Ok(())
}

/// One field of `nvidia-smi --query-gpu` (e.g. `memory.free`, `compute_cap`) for CUDA device
/// `index` as this process numbers it, without units; `None` where `nvidia-smi` is missing or
/// says nothing usable. (CUDA numbers devices fastest first unless CUDA_DEVICE_ORDER is
/// PCI_BUS_ID, `nvidia-smi` by bus: on a machine of mixed GPUs without CUDA_VISIBLE_DEVICES the
/// two can differ.)
pub fn nvidia_smi(index: usize, field: &str) -> Option<String> {
    let visible = std::env::var("CUDA_VISIBLE_DEVICES").ok();
    let id = nvidia_smi_id(index, visible.as_deref())?;
    let out = std::process::Command::new("nvidia-smi")
        .args([
            &format!("--query-gpu={field}"),
            "--format=csv,noheader,nounits",
            &format!("--id={id}"),
        ])
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    first_value(&String::from_utf8_lossy(&out.stdout))
}

/// The `nvidia-smi --id` of the process's CUDA device `index`: the index itself, or the
/// index-th entry of CUDA_VISIBLE_DEVICES (an index or a UUID) when that is set.
fn nvidia_smi_id(index: usize, visible: Option<&str>) -> Option<String> {
    match visible {
        None => Some(index.to_string()),
        Some(list) => list
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .nth(index)
            .map(str::to_string),
    }
}

/// The first line of a query's output, unless it is empty or `[N/A]`-like.
fn first_value(text: &str) -> Option<String> {
    let v = text.lines().next()?.trim();
    (!v.is_empty() && !v.starts_with('[')).then(|| v.to_string())
}

/// The precision VGGT runs at by default on `device`, as the reference picks its autocast type:
/// bf16 on GPUs of compute capability 8 and up, f16 below; f32 on the CPU, on Apple GPUs and
/// where the capability cannot be read.
pub fn vggt_default_precision(device: Device) -> Precision {
    let Device::Cuda(i) = device else {
        return Precision::F32;
    };
    let major = nvidia_smi(i, "compute_cap")
        .and_then(|c| c.split('.').next().and_then(|m| m.parse::<u32>().ok()));
    match major {
        Some(m) if m >= 8 => Precision::Bf16,
        Some(_) => Precision::F16,
        None => {
            tracing::warn!(
                "cannot read GPU {i}'s compute capability (nvidia-smi); VGGT runs in f32"
            );
            Precision::F32
        }
    }
}

/// The libtorch this process runs on and the devices it can use, for `geoid --version`.
#[derive(Debug, Clone)]
pub struct TorchInfo {
    /// Version string of the loaded libtorch (e.g. `2.11.0+cu130`), when it can be found.
    pub version: Option<String>,
    /// Folder of the loaded `libtorch_cpu.so`.
    pub library: Option<PathBuf>,
    /// CUDA devices visible.
    pub cuda_devices: i64,
    /// Whether cuDNN is usable.
    pub cudnn: bool,
    /// CUDA runtime version libtorch was built with (e.g. 13000), 0 without CUDA.
    pub cuda_runtime: i64,
    /// Whether Apple's Metal backend is usable.
    pub mps: bool,
}

impl TorchInfo {
    /// Reads it off the running process.
    pub fn current() -> Self {
        let library = loaded_libtorch_dir();
        let version = library.as_deref().and_then(read_version);
        let has_cuda = tch::utils::has_cuda();
        Self {
            version,
            library,
            cuda_devices: tch::Cuda::device_count(),
            cudnn: tch::Cuda::cudnn_is_available(),
            cuda_runtime: if has_cuda {
                tch::utils::version_cudart()
            } else {
                0
            },
            mps: tch::utils::has_mps(),
        }
    }

    /// One line per fact.
    pub fn describe(&self) -> String {
        let mut s = format!(
            "libtorch {}{}\ndevices: cpu",
            self.version.as_deref().unwrap_or("(version unknown)"),
            self.library
                .as_ref()
                .map(|p| format!(" ({})", p.display()))
                .unwrap_or_default()
        );
        for i in 0..self.cuda_devices {
            s.push_str(&format!(", cuda:{i}"));
        }
        if self.mps {
            s.push_str(", mps");
        }
        if self.cuda_runtime > 0 {
            let (major, minor) = (self.cuda_runtime / 1000, (self.cuda_runtime % 1000) / 10);
            s.push_str(&format!(
                "\ncuda runtime {major}.{minor}, cudnn {}",
                if self.cudnn {
                    "available"
                } else {
                    "unavailable"
                }
            ));
            if self.cuda_devices == 0 {
                s.push_str("\n(libtorch has CUDA but sees no GPU: no driver or no device)");
            }
        }
        s
    }
}

/// The folder of the `libtorch_cpu` mapped into this process (Linux), from /proc/self/maps.
fn loaded_libtorch_dir() -> Option<PathBuf> {
    let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
    maps.lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .find(|p| p.ends_with("/libtorch_cpu.so"))
        .and_then(|p| PathBuf::from(p).parent().map(PathBuf::from))
}

/// The version of the libtorch in `lib`: the PyPI wheel's `torch/version.py`, or a standalone
/// libtorch's `build-version`.
fn read_version(lib: &std::path::Path) -> Option<String> {
    let root = lib.parent()?;
    if let Ok(text) = std::fs::read_to_string(root.join("version.py")) {
        let line = text.lines().find(|l| l.starts_with("__version__"))?;
        return line.split(['\'', '"']).nth(1).map(str::to_string);
    }
    std::fs::read_to_string(root.join("build-version"))
        .ok()
        .map(|s| s.trim().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gpu_queries_go_to_the_device_this_process_sees() {
        assert_eq!(nvidia_smi_id(1, None).as_deref(), Some("1"));
        assert_eq!(nvidia_smi_id(1, Some("3, 5")).as_deref(), Some("5"));
        assert_eq!(
            nvidia_smi_id(0, Some("GPU-8f2a")).as_deref(),
            Some("GPU-8f2a")
        );
        assert_eq!(nvidia_smi_id(2, Some("3,5")), None);
        assert_eq!(first_value("80000\n").as_deref(), Some("80000"));
        assert_eq!(first_value("[N/A]\n"), None);
        assert_eq!(vggt_default_precision(Device::Cpu), Precision::F32);
        assert_eq!(vggt_default_precision(Device::Mps), Precision::F32);
    }
}
