//! Enables the Armv7E-M DSP kernel (`cfg(yopo_arm_dsp)`, see `src/arch/`) on targets whose
//! architecture has the DSP extension (SMLAD, SXTB16). Stable rustc does not expose
//! `target_feature = "dsp"` to `cfg`, so the target name decides: `thumbv7em-*`
//! (Cortex-M4/M7) and `thumbv8m.main-*` (Cortex-M33/M35P/M55; the DSP extension is
//! optional there but present on the common parts).
fn main() {
    println!("cargo::rustc-check-cfg=cfg(yopo_arm_dsp)");
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=YOPO_NO_DSP");
    let target = std::env::var("TARGET").unwrap_or_default();
    let dsp = target.starts_with("thumbv7em-") || target.starts_with("thumbv8m.main-");
    if dsp && std::env::var_os("YOPO_NO_DSP").is_none() {
        println!("cargo::rustc-cfg=yopo_arm_dsp");
    }
}
