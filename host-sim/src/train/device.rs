//! The device a training run computes on: burn's pure-Rust CPU backend (`flex`, always built),
//! or a GPU through burn's CubeCL backends when the host harness is built with them
//! (`--features wgpu`: Vulkan, Metal or DX12 through wgpu; `--features cuda`: NVIDIA CUDA,
//! loaded at run time, so building needs no CUDA toolkit).
//!
//! The same training code runs on every device: `Device` is burn's dispatch device, and the
//! autodiff wrapper is put around whichever was chosen. Nothing here needs a GPU unless one
//! is asked for.

use anyhow::{bail, Result};
use burn::tensor::Device;

/// The device names `yopo train --device` accepts in this build.
pub fn names() -> Vec<&'static str> {
    let mut v = vec!["cpu"];
    if cfg!(feature = "wgpu") {
        v.push("wgpu[:N]");
    }
    if cfg!(feature = "cuda") {
        v.push("cuda[:N]");
    }
    v
}

/// Parses `cpu` (burn-flex), `wgpu` / `wgpu:N` (the N-th discrete GPU; plain `wgpu`: wgpu's
/// default adapter) or `cuda` / `cuda:N`, and returns the plain (not autodiff) device.
pub fn parse(name: &str) -> Result<Device> {
    let (kind, index) = match name.split_once(':') {
        Some((k, i)) => {
            let i: usize = i
                .parse()
                .map_err(|_| anyhow::anyhow!("device `{name}`: `{i}` is not a device index"))?;
            (k, Some(i))
        }
        None => (name, None),
    };
    match kind {
        "cpu" | "flex" if index.is_none() => Ok(Device::flex()),
        #[cfg(feature = "wgpu")]
        "wgpu" => {
            use burn::tensor::DeviceKind;
            Ok(Device::wgpu(match index {
                Some(i) => DeviceKind::DiscreteGpu(i),
                None => DeviceKind::DefaultDevice,
            }))
        }
        #[cfg(feature = "cuda")]
        "cuda" => Ok(Device::cuda(index.unwrap_or(0))),
        // Unreachable in a build with both features.
        #[allow(unreachable_patterns)]
        "wgpu" | "cuda" => bail!(
            "device `{name}`: this yopo was built without the `{kind}` feature \
             (cargo build --release -p yopo-host --features {kind})"
        ),
        _ => bail!(
            "unknown device `{name}` (this build has: {})",
            names().join(", ")
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_is_always_there_and_errors_say_what_to_do() {
        assert!(parse("cpu").is_ok());
        assert!(parse("flex").is_ok());
        let e = parse("tpu").unwrap_err().to_string();
        assert!(
            e.contains("unknown device `tpu`") && e.contains("cpu"),
            "{e}"
        );
        assert!(parse("cpu:1").is_err());
        let e = parse("cuda:x").unwrap_err().to_string();
        assert!(e.contains("not a device index"), "{e}");
        if !cfg!(feature = "cuda") {
            let e = parse("cuda:0").unwrap_err().to_string();
            assert!(e.contains("--features cuda"), "{e}");
        }
        if !cfg!(feature = "wgpu") {
            let e = parse("wgpu").unwrap_err().to_string();
            assert!(e.contains("--features wgpu"), "{e}");
        }
    }
}
