//! The Armv7E-M DSP instructions the kernel uses (`SMLAD`, `SXTB16`, `SXTAB16`, the latter two
//! also with `ROR #8`), one function per form.
//!
//! On a DSP core (`cfg(yopo_arm_dsp)`, set by `core/build.rs` for `thumbv7em-*` and
//! `thumbv8m.main-*`) each function is one instruction in an `asm!` block. Everywhere else it
//! is the bit-exact Rust model of that instruction from [`emulated`], so the kernel in
//! [`super::dsp`] runs, and is tested against the reference kernel, on the host too. The
//! firmware's `kernels` binary checks in QEMU that the `asm!` versions equal the models.
//!
//! Packed operands: a `u32` holds two 16-bit lanes, `lo = bits 0..16`, `hi = bits 16..32`.

/// Bit-exact models of the instructions, in plain Rust (Arm ARM, Armv7-M, A7.7).
pub mod emulated {
    #[inline(always)]
    fn lo(x: u32) -> i32 {
        x as u16 as i16 as i32
    }

    #[inline(always)]
    fn hi(x: u32) -> i32 {
        (x >> 16) as u16 as i16 as i32
    }

    #[inline(always)]
    fn pack(lo: i32, hi: i32) -> u32 {
        (lo as u16 as u32) | ((hi as u16 as u32) << 16)
    }

    /// `SMLAD acc, a, b`: `acc + lo(a) * lo(b) + hi(a) * hi(b)`, modulo `2^32` (the hardware
    /// only sets the sticky Q flag on overflow; the result wraps).
    #[inline(always)]
    pub fn smlad(a: u32, b: u32, acc: i32) -> i32 {
        acc.wrapping_add(lo(a) * lo(b)).wrapping_add(hi(a) * hi(b))
    }

    /// `SXTB16 x`: bytes 0 and 2 of `x`, sign-extended into the low and high lanes.
    #[inline(always)]
    pub fn sxtb16(x: u32) -> u32 {
        pack(x as u8 as i8 as i32, (x >> 16) as u8 as i8 as i32)
    }

    /// `SXTB16 x, ROR #8`: bytes 1 and 3 of `x`, sign-extended into the low and high lanes.
    #[inline(always)]
    pub fn sxtb16_ror8(x: u32) -> u32 {
        sxtb16(x.rotate_right(8))
    }

    /// `SXTAB16 off, x`: `off + SXTB16 x`, lane by lane, each lane modulo `2^16`.
    #[inline(always)]
    pub fn sxtab16(off: u32, x: u32) -> u32 {
        let s = sxtb16(x);
        pack(lo(off) + lo(s), hi(off) + hi(s))
    }

    /// `SXTAB16 off, x, ROR #8`: `off + SXTB16 (x ROR 8)`, lane by lane.
    #[inline(always)]
    pub fn sxtab16_ror8(off: u32, x: u32) -> u32 {
        sxtab16(off, x.rotate_right(8))
    }
}

#[cfg(not(yopo_arm_dsp))]
pub use emulated::{smlad, sxtab16, sxtab16_ror8, sxtb16, sxtb16_ror8};

#[cfg(yopo_arm_dsp)]
pub use dsp_asm::{smlad, sxtab16, sxtab16_ror8, sxtb16, sxtb16_ror8};

/// The instructions themselves. Every block below reads only its register operands and
/// writes only its output register: no memory access (`nomem`), no stack (`nostack`), no
/// other side effect the program can observe (`pure`; `SMLAD` may set the sticky Q flag,
/// which nothing in this crate reads, and it is therefore not marked `preserves_flags`).
/// Any input bit pattern is valid for these instructions, so no invariant is required of
/// the caller: they are safe functions.
#[cfg(yopo_arm_dsp)]
mod dsp_asm {
    use core::arch::asm;

    /// `SMLAD`: see [`super::emulated::smlad`].
    #[inline(always)]
    pub fn smlad(a: u32, b: u32, acc: i32) -> i32 {
        let r: i32;
        // SAFETY: register-only arithmetic instruction (see the module documentation).
        unsafe {
            asm!(
                "smlad {r}, {a}, {b}, {acc}",
                r = lateout(reg) r,
                a = in(reg) a,
                b = in(reg) b,
                acc = in(reg) acc,
                options(pure, nomem, nostack),
            );
        }
        r
    }

    /// `SXTB16`: see [`super::emulated::sxtb16`].
    #[inline(always)]
    pub fn sxtb16(x: u32) -> u32 {
        let r: u32;
        // SAFETY: register-only arithmetic instruction, flags untouched.
        unsafe {
            asm!(
                "sxtb16 {r}, {x}",
                r = lateout(reg) r,
                x = in(reg) x,
                options(pure, nomem, nostack, preserves_flags),
            );
        }
        r
    }

    /// `SXTB16 .., ROR #8`: see [`super::emulated::sxtb16_ror8`].
    #[inline(always)]
    pub fn sxtb16_ror8(x: u32) -> u32 {
        let r: u32;
        // SAFETY: register-only arithmetic instruction, flags untouched.
        unsafe {
            asm!(
                "sxtb16 {r}, {x}, ror #8",
                r = lateout(reg) r,
                x = in(reg) x,
                options(pure, nomem, nostack, preserves_flags),
            );
        }
        r
    }

    /// `SXTAB16`: see [`super::emulated::sxtab16`].
    #[inline(always)]
    pub fn sxtab16(off: u32, x: u32) -> u32 {
        let r: u32;
        // SAFETY: register-only arithmetic instruction, flags untouched.
        unsafe {
            asm!(
                "sxtab16 {r}, {off}, {x}",
                r = lateout(reg) r,
                off = in(reg) off,
                x = in(reg) x,
                options(pure, nomem, nostack, preserves_flags),
            );
        }
        r
    }

    /// `SXTAB16 .., ROR #8`: see [`super::emulated::sxtab16_ror8`].
    #[inline(always)]
    pub fn sxtab16_ror8(off: u32, x: u32) -> u32 {
        let r: u32;
        // SAFETY: register-only arithmetic instruction, flags untouched.
        unsafe {
            asm!(
                "sxtab16 {r}, {off}, {x}, ror #8",
                r = lateout(reg) r,
                off = in(reg) off,
                x = in(reg) x,
                options(pure, nomem, nostack, preserves_flags),
            );
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::emulated::*;

    #[test]
    fn models_match_the_architecture_examples() {
        // Lanes: lo(a)*lo(b) + hi(a)*hi(b) + acc.
        let a = (3u32) | ((-2i16 as u16 as u32) << 16);
        let b = (-7i16 as u16 as u32) | (5u32 << 16);
        assert_eq!(smlad(a, b, 100), 100 - 21 - 10);
        // Wraps modulo 2^32.
        let m = 0x8000_8000u32; // both lanes -32768
        assert_eq!(smlad(m, m, i32::MAX), i32::MAX.wrapping_add(1 << 31));
        // Bytes 0 and 2 / 1 and 3, sign-extended.
        assert_eq!(sxtb16(0x7F80_01FF), 0xFF80_FFFF);
        assert_eq!(sxtb16_ror8(0x7F80_01FF), 0x007F_0001);
        // Lane-wise add of an offset (here -(-128) = 128 in both lanes).
        let off = 128u32 * 0x1_0001;
        assert_eq!(sxtab16(off, 0x0080_0080), 0);
        assert_eq!(sxtab16_ror8(off, 0x7F00_7F00), 255 * 0x1_0001);
    }
}
