//! bel's compute kernels: each family is `wgsl/<name>.wgsl` plus `src/<name>.rs`, which holds
//! the `#[repr(C)]` Pod types both sides share, the rayon CPU twin doing the same arithmetic, and
//! the tolerance against an f64 reference in its docs.
//!
//! [`KERNELS`] is the table the runtime compiles from and the tests validate: a kernel's source
//! is its library files (functions only) followed by its own file.

pub mod closest_point;
pub mod fastslam;
pub mod gauss_logpdf;
pub mod geodesic;
pub mod logsumexp;
pub mod loopy_bp;
pub mod moments;
pub mod philox;
pub mod resample;
pub mod rng;
pub mod slam_model;
pub mod table_ops;

/// A WGSL source file of the crate.
#[derive(Clone, Copy, Debug)]
pub struct WgslFile {
    pub name: &'static str,
    pub source: &'static str,
}

macro_rules! wgsl_file {
    ($name:literal) => {
        WgslFile { name: $name, source: include_str!(concat!("../wgsl/", $name, ".wgsl")) }
    };
}

pub const PHILOX_WGSL: WgslFile = wgsl_file!("philox");
pub const SLAM_MODEL_WGSL: WgslFile = wgsl_file!("slam_model");

/// One kernel family: a shader module with several entry points.
#[derive(Clone, Copy, Debug)]
pub struct Kernel {
    pub name: &'static str,
    /// Function libraries prepended to `file`.
    pub libraries: &'static [WgslFile],
    pub file: WgslFile,
    pub entry_points: &'static [&'static str],
}

impl Kernel {
    /// The complete module source.
    pub fn source(&self) -> String {
        let mut s = String::new();
        for lib in self.libraries {
            s.push_str(lib.source);
            s.push('\n');
        }
        s.push_str(self.file.source);
        s
    }
}

pub const RNG: Kernel = Kernel {
    name: "rng",
    libraries: &[PHILOX_WGSL],
    file: wgsl_file!("rng"),
    entry_points: &["fill_uniform", "fill_normal"],
};

pub const GAUSS_LOGPDF: Kernel =
    Kernel { name: "gauss_logpdf", libraries: &[], file: wgsl_file!("gauss_logpdf"), entry_points: &["gauss_logpdf"] };

pub const LOGSUMEXP: Kernel = Kernel {
    name: "logsumexp",
    libraries: &[],
    file: wgsl_file!("logsumexp"),
    entry_points: &["lse_partial", "lse_combine", "normalize"],
};

pub const RESAMPLE: Kernel = Kernel {
    name: "resample",
    libraries: &[PHILOX_WGSL],
    file: wgsl_file!("resample"),
    entry_points: &["scan_weights", "scan_u32", "scan_add", "search"],
};

pub const FASTSLAM: Kernel = Kernel {
    name: "fastslam",
    libraries: &[PHILOX_WGSL, SLAM_MODEL_WGSL],
    file: wgsl_file!("fastslam"),
    entry_points: &["predict", "observe"],
};

pub const TABLE_OPS: Kernel = Kernel {
    name: "table_ops",
    libraries: &[],
    file: wgsl_file!("table_ops"),
    entry_points: &["init", "gather", "scale", "divide", "absorb"],
};

pub const MOMENTS: Kernel =
    Kernel { name: "moments", libraries: &[], file: wgsl_file!("moments"), entry_points: &["softmax_moments"] };

pub const LOOPY_BP: Kernel =
    Kernel { name: "loopy_bp", libraries: &[], file: wgsl_file!("loopy_bp"), entry_points: &["bp_messages"] };

pub const CLOSEST_POINT: Kernel = Kernel {
    name: "closest_point",
    libraries: &[],
    file: wgsl_file!("closest_point"),
    entry_points: &["closest_point"],
};

pub const GEODESIC: Kernel =
    Kernel { name: "geodesic", libraries: &[], file: wgsl_file!("geodesic"), entry_points: &["geodesic_relax"] };

/// Every kernel, for the runtime's pipeline cache and the validation tests.
pub const KERNELS: &[Kernel] =
    &[RNG, GAUSS_LOGPDF, LOGSUMEXP, RESAMPLE, FASTSLAM, TABLE_OPS, MOMENTS, LOOPY_BP, CLOSEST_POINT, GEODESIC];

/// Every library file (validated on its own as well).
pub const LIBRARIES: &[WgslFile] = &[PHILOX_WGSL, SLAM_MODEL_WGSL];
