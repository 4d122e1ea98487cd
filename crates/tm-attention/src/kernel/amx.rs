//! AMX tiles for the bf16 value products of inference passes ([`super::KernelPath::Amx`]): one
//! `tdpbf16ps` multiplies a 16-row × 32-key block of bf16 probabilities by the values of those
//! 32 keys (bf16 pairs, 16 channels) into 16 × 16 f32 sums, the work of 512 AVX-512 FMAs.
//!
//! The kernel drives the tiles through [`Tiles`]: [`Hardware`] runs the AMX instructions;
//! [`Emulated`] computes what `tdpbf16ps` is specified to (each bf16 product exact in f32, the
//! two of a pair added in turn, even key first, round to nearest even, subnormal inputs and sums
//! flushed to zero), so the kernel's blocking and layouts are tested on any CPU with AVX-512
//! BF16, and the hardware against it where there is AMX.
use std::sync::OnceLock;

/// Accumulator tiles, one per 16 channels of a row (`tmm0` .. `tmm3`); A and B are the two after.
const ACCUMULATORS: usize = 4;

/// Whether this CPU has AMX tiles with bf16 products (`amx_tile`, `amx_bf16`) and the OS has let
/// this process use them (Linux: `arch_prctl(ARCH_REQ_XCOMP_PERM, XTILEDATA)`, asked once). The
/// AVX-512 the rest of the kernel needs is [`super::KernelPath::runs_here`]'s to check.
pub(super) fn available() -> bool {
    use core::arch::x86_64::{__cpuid_count, __get_cpuid_max};
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        // CPUID leaf 7, sub-leaf 0, EDX: bit 22 AMX-BF16, bit 24 AMX-TILE (where leaf 7 exists).
        let edx = if __get_cpuid_max(0).0 >= 7 { __cpuid_count(7, 0).edx } else { 0 };
        edx & (1 << 22) != 0 && edx & (1 << 24) != 0 && tile_data_permitted()
    })
}

/// Asks Linux for the tile data state (`ARCH_REQ_XCOMP_PERM` = 0x1023, `XFEATURE_XTILEDATA` =
/// 18); other systems are not asked, and their AMX is not used.
fn tile_data_permitted() -> bool {
    #[cfg(target_os = "linux")]
    {
        let ret: i64;
        // SAFETY: arch_prctl (syscall 158) only reads its two integer arguments; the syscall
        // clobbers rcx and r11.
        unsafe {
            core::arch::asm!(
                "syscall",
                inlateout("rax") 158i64 => ret,
                in("rdi") 0x1023i64,
                in("rsi") 18i64,
                lateout("rcx") _,
                lateout("r11") _,
                options(nostack),
            );
        }
        ret == 0
    }
    #[cfg(not(target_os = "linux"))]
    false
}

/// The tile registers as the kernel uses them: accumulators `C0 .. C3` (16 rows × 16 f32), `A`
/// (16 rows × 16 bf16 pairs, the probabilities of 32 keys) and `B` (16 rows × 16 bf16 pairs, the
/// values of 32 keys, row `k` pairing keys `2k` and `2k + 1` per channel). Strides are in bytes.
pub(super) trait Tiles {
    /// Configures the tiles for this thread.
    ///
    /// # Safety
    /// The CPU must have what the implementation runs on ([`available`] for [`Hardware`]).
    unsafe fn begin() -> Self;
    /// `C_c` ← 16 rows of 16 `f32` from `p`.
    ///
    /// # Safety
    /// `c < 4`; the 16 rows must be readable.
    unsafe fn load_acc(&mut self, c: usize, p: *const f32, stride: usize);
    /// 16 rows of 16 `f32` at `p` ← `C_c`.
    ///
    /// # Safety
    /// `c < 4`; the 16 rows must be writable.
    unsafe fn store_acc(&mut self, c: usize, p: *mut f32, stride: usize);
    /// `A` ← 16 rows of 16 bf16 pairs from `p`.
    ///
    /// # Safety
    /// The 16 rows must be readable.
    unsafe fn load_a(&mut self, p: *const f32, stride: usize);
    /// `C_c += A · B`, `B` the 16 rows of 16 bf16 pairs at `p`.
    ///
    /// # Safety
    /// `c < 4`; the 16 rows must be readable.
    unsafe fn dot(&mut self, c: usize, p: *const f32, stride: usize);
}

/// The tile configuration `ldtilecfg` reads: palette 1, every tile 16 rows of 64 bytes.
#[repr(C, align(64))]
struct TileConfig {
    palette: u8,
    start_row: u8,
    reserved: [u8; 14],
    colsb: [u16; 16],
    rows: [u8; 16],
}

/// Tiles `tmm0` .. `tmm3` the accumulators, `tmm4` A, `tmm5` B. Released when dropped.
pub(super) struct Hardware(());

/// One instruction, `$pre tmmN $post`, on accumulator `$c` (`tmm0` .. `tmm3`).
macro_rules! on_acc {
    ($c:expr, $pre:literal, $post:literal, $($args:tt)*) => {
        match $c {
            0 => core::arch::asm!(concat!($pre, "tmm0", $post), $($args)*),
            1 => core::arch::asm!(concat!($pre, "tmm1", $post), $($args)*),
            2 => core::arch::asm!(concat!($pre, "tmm2", $post), $($args)*),
            _ => core::arch::asm!(concat!($pre, "tmm3", $post), $($args)*),
        }
    };
}

impl Tiles for Hardware {
    unsafe fn begin() -> Self {
        let mut cfg = TileConfig { palette: 1, start_row: 0, reserved: [0; 14], colsb: [0; 16], rows: [0; 16] };
        for t in 0..ACCUMULATORS + 2 {
            (cfg.colsb[t], cfg.rows[t]) = (64, 16);
        }
        // SAFETY: the CPU has AMX and the process its permission (the caller's contract).
        unsafe { core::arch::asm!("ldtilecfg [{}]", in(reg) &cfg, options(nostack, readonly)) };
        Hardware(())
    }
    #[inline(always)]
    unsafe fn load_acc(&mut self, c: usize, p: *const f32, stride: usize) {
        // SAFETY: the rows are readable (the caller's contract).
        unsafe { on_acc!(c, "tileloadd ", ", [{p} + {s}*1]", p = in(reg) p, s = in(reg) stride, options(nostack, readonly)) }
    }
    #[inline(always)]
    unsafe fn store_acc(&mut self, c: usize, p: *mut f32, stride: usize) {
        // SAFETY: the rows are writable (the caller's contract).
        unsafe { on_acc!(c, "tilestored [{p} + {s}*1], ", "", p = in(reg) p, s = in(reg) stride, options(nostack)) }
    }
    #[inline(always)]
    unsafe fn load_a(&mut self, p: *const f32, stride: usize) {
        // SAFETY: the rows are readable (the caller's contract).
        unsafe { core::arch::asm!("tileloadd tmm4, [{p} + {s}*1]", p = in(reg) p, s = in(reg) stride, options(nostack, readonly)) }
    }
    #[inline(always)]
    unsafe fn dot(&mut self, c: usize, p: *const f32, stride: usize) {
        // SAFETY: the rows are readable (the caller's contract).
        unsafe {
            core::arch::asm!("tileloadd tmm5, [{p} + {s}*1]", p = in(reg) p, s = in(reg) stride, options(nostack, readonly));
            on_acc!(c, "tdpbf16ps ", ", tmm4, tmm5", options(nostack, nomem));
        }
    }
}

impl Drop for Hardware {
    fn drop(&mut self) {
        // SAFETY: the tiles were configured by `begin`.
        unsafe { core::arch::asm!("tilerelease", options(nostack, nomem)) }
    }
}

/// `tdpbf16ps` as specified, in plain Rust.
#[cfg(test)]
pub(super) struct Emulated {
    c: [[f32; 256]; ACCUMULATORS],
    a: [u32; 256],
}

/// A bf16 (the low 16 bits of `h`) as an `f32`, subnormals as zero.
#[cfg(test)]
fn bf16_daz(h: u32) -> f32 {
    ftz(f32::from_bits((h & 0xffff) << 16))
}

#[cfg(test)]
fn ftz(x: f32) -> f32 {
    if x.is_subnormal() {
        0.0f32.copysign(x)
    } else {
        x
    }
}

/// 16 rows of 16 32-bit words from `p`, rows `stride` bytes apart, as bits.
///
/// # Safety
/// The 16 rows must be readable.
#[cfg(test)]
unsafe fn rows_at(p: *const f32, stride: usize) -> [u32; 256] {
    // SAFETY: the rows are readable (the caller's contract).
    core::array::from_fn(|i| unsafe { (*p.byte_add(i / 16 * stride).add(i % 16)).to_bits() })
}

#[cfg(test)]
impl Tiles for Emulated {
    unsafe fn begin() -> Self {
        Emulated { c: [[0.0; 256]; ACCUMULATORS], a: [0; 256] }
    }
    unsafe fn load_acc(&mut self, c: usize, p: *const f32, stride: usize) {
        // SAFETY: the rows are readable (the caller's contract).
        self.c[c] = unsafe { rows_at(p, stride) }.map(f32::from_bits);
    }
    unsafe fn store_acc(&mut self, c: usize, p: *mut f32, stride: usize) {
        for r in 0..16 {
            for n in 0..16 {
                // SAFETY: the rows are writable (the caller's contract).
                unsafe { *p.byte_add(r * stride).add(n) = self.c[c][r * 16 + n] };
            }
        }
    }
    unsafe fn load_a(&mut self, p: *const f32, stride: usize) {
        // SAFETY: as for `load_acc`.
        self.a = unsafe { rows_at(p, stride) };
    }
    unsafe fn dot(&mut self, c: usize, p: *const f32, stride: usize) {
        // SAFETY: as for `load_acc`.
        let b = unsafe { rows_at(p, stride) };
        for m in 0..16 {
            for k in 0..16 {
                let a = self.a[m * 16 + k];
                for n in 0..16 {
                    let (bk, acc) = (b[k * 16 + n], &mut self.c[c][m * 16 + n]);
                    *acc = ftz(*acc + bf16_daz(a) * bf16_daz(bk));
                    *acc = ftz(*acc + bf16_daz(a >> 16) * bf16_daz(bk >> 16));
                }
            }
        }
    }
}
