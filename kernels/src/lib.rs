//! bel's compute kernels: each family is `wgsl/<name>.wgsl` plus `src/<name>.rs`, which holds
//! the `#[repr(C)]` Pod types both sides share, the rayon CPU twin doing the same arithmetic, and
//! the tolerance against an f64 reference in its docs.
//!
//! [`KERNELS`] is the table the runtime compiles from and the tests validate: a kernel's source
//! is its library files (functions only) followed by its own file.

pub mod beam_pass;
pub mod closest_point;
pub mod fastslam;
pub mod gauss_logpdf;
pub mod geodesic;
pub mod kalman;
pub mod logsumexp;
pub mod loopy_bp;
pub mod moments;
pub mod part_cost;
pub mod philox;
pub mod resample;
pub mod rng;
pub mod segment_assign;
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

/// How a binding slot is declared in the WGSL.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// `var<uniform>`: a parameter block.
    Uniform,
    /// `var<storage, read>`.
    Read,
    /// `var<storage, read_write>`.
    ReadWrite,
}

/// A binding slot of group 0: its index, the WGSL variable's name and how it is declared. The
/// runtime checks every binding an operation records against its kernel's slots, and
/// `tests/wgsl_contract.rs` checks the slots against the WGSL, so the host's binding lists
/// and the shaders cannot drift apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Slot {
    pub binding: u32,
    pub name: &'static str,
    pub access: Access,
}

const fn slot(binding: u32, name: &'static str, access: Access) -> Slot {
    Slot { binding, name, access }
}

/// One kernel family: a shader module with several entry points.
#[derive(Clone, Copy, Debug)]
pub struct Kernel {
    pub name: &'static str,
    /// Function libraries prepended to `file`.
    pub libraries: &'static [WgslFile],
    pub file: WgslFile,
    pub entry_points: &'static [&'static str],
    /// Every binding slot of group 0, ascending.
    pub slots: &'static [Slot],
}

impl Kernel {
    /// The slot at `binding`, if the module declares one.
    pub fn slot(&self, binding: u32) -> Option<&Slot> {
        self.slots.iter().find(|s| s.binding == binding)
    }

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
    slots: &[slot(0, "params", Access::Uniform), slot(1, "out", Access::ReadWrite)],
};

pub const GAUSS_LOGPDF: Kernel = Kernel {
    name: "gauss_logpdf",
    libraries: &[],
    file: wgsl_file!("gauss_logpdf"),
    entry_points: &["gauss_logpdf"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "resid", Access::Read),
        slot(2, "cov", Access::Read),
        slot(3, "out", Access::ReadWrite),
    ],
};

pub const LOGSUMEXP: Kernel = Kernel {
    name: "logsumexp",
    libraries: &[],
    file: wgsl_file!("logsumexp"),
    entry_points: &["lse_partial", "lse_combine", "normalize"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "logw", Access::Read),
        slot(2, "states_in", Access::Read),
        slot(3, "states_out", Access::ReadWrite),
        slot(4, "nparams", Access::Uniform),
        slot(5, "weights", Access::ReadWrite),
    ],
};

pub const RESAMPLE: Kernel = Kernel {
    name: "resample",
    libraries: &[PHILOX_WGSL],
    file: wgsl_file!("resample"),
    entry_points: &["scan_weights", "scan_u32", "scan_add", "search"],
    slots: &[
        slot(0, "scan_params", Access::Uniform),
        slot(1, "weights", Access::Read),
        slot(2, "values", Access::Read),
        slot(3, "cum", Access::ReadWrite),
        slot(4, "block_sums", Access::ReadWrite),
        slot(5, "block_offsets", Access::Read),
        slot(6, "search_params", Access::Uniform),
        slot(7, "cum_in", Access::Read),
        slot(8, "ancestors", Access::ReadWrite),
    ],
};

pub const FASTSLAM: Kernel = Kernel {
    name: "fastslam",
    libraries: &[PHILOX_WGSL, SLAM_MODEL_WGSL],
    file: wgsl_file!("fastslam"),
    entry_points: &["predict", "observe"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "controls", Access::Read),
        slot(2, "poses", Access::ReadWrite),
        slot(3, "observations", Access::Read),
        slot(4, "candidates", Access::Read),
        slot(5, "assoc", Access::ReadWrite),
        slot(6, "dlogw", Access::ReadWrite),
    ],
};

pub const TABLE_OPS: Kernel = Kernel {
    name: "table_ops",
    libraries: &[],
    file: wgsl_file!("table_ops"),
    entry_points: &["init", "gather", "scale", "divide", "absorb"],
    slots: &[
        slot(0, "op", Access::Uniform),
        slot(1, "arena", Access::ReadWrite),
        slot(2, "messages", Access::ReadWrite),
        slot(3, "index", Access::Read),
        slot(4, "logs", Access::ReadWrite),
        slot(5, "potentials", Access::Read),
    ],
};

pub const MOMENTS: Kernel = Kernel {
    name: "moments",
    libraries: &[],
    file: wgsl_file!("moments"),
    entry_points: &["softmax_moments"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "means", Access::Read),
        slot(2, "chols", Access::Read),
        slot(3, "components", Access::Read),
        slot(4, "families", Access::Read),
        slot(5, "rule_points", Access::Read),
        slot(6, "rule_weights", Access::Read),
        slot(7, "out", Access::ReadWrite),
    ],
};

pub const LOOPY_BP: Kernel = Kernel {
    name: "loopy_bp",
    libraries: &[],
    file: wgsl_file!("loopy_bp"),
    entry_points: &["bp_messages"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "edges", Access::Read),
        slot(2, "unary", Access::Read),
        slot(3, "positions", Access::Read),
        slot(4, "in_start", Access::Read),
        slot(5, "in_edges", Access::Read),
        slot(6, "tables", Access::Read),
        slot(7, "msg_old", Access::Read),
        slot(8, "msg_new", Access::ReadWrite),
    ],
};

pub const CLOSEST_POINT: Kernel = Kernel {
    name: "closest_point",
    libraries: &[],
    file: wgsl_file!("closest_point"),
    entry_points: &["closest_point"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "nodes", Access::Read),
        slot(2, "tris", Access::Read),
        slot(3, "queries", Access::Read),
        slot(4, "hits", Access::ReadWrite),
    ],
};

pub const GEODESIC: Kernel = Kernel {
    name: "geodesic",
    libraries: &[],
    file: wgsl_file!("geodesic"),
    entry_points: &["geodesic_relax"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "offsets", Access::Read),
        slot(2, "neighbours", Access::Read),
        slot(3, "weights", Access::Read),
        slot(4, "src", Access::Read),
        slot(5, "dst", Access::ReadWrite),
        slot(6, "changed", Access::ReadWrite),
    ],
};

pub const PART_COST: Kernel = Kernel {
    name: "part_cost",
    libraries: &[],
    file: wgsl_file!("part_cost"),
    entry_points: &["part_cost"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "rest", Access::Read),
        slot(2, "poses", Access::Read),
        slot(3, "transforms", Access::Read),
        slot(4, "costs", Access::ReadWrite),
    ],
};

pub const SEGMENT_ASSIGN: Kernel = Kernel {
    name: "segment_assign",
    libraries: &[],
    file: wgsl_file!("segment_assign"),
    entry_points: &["segment_assign"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "points", Access::Read),
        slot(2, "segments", Access::Read),
        slot(3, "assignments", Access::ReadWrite),
        slot(4, "cell_start", Access::Read),
        slot(5, "cell_segments", Access::Read),
    ],
};

pub const BEAM_PASS: Kernel = Kernel {
    name: "beam_pass",
    libraries: &[],
    file: wgsl_file!("beam_pass"),
    entry_points: &["beam_pass"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "beams", Access::Read),
        slot(2, "segments", Access::Read),
        slot(3, "passes", Access::ReadWrite),
    ],
};

/// Every kernel, for the runtime's pipeline cache and the validation tests.
pub const KALMAN: Kernel = Kernel {
    name: "kalman",
    libraries: &[],
    file: wgsl_file!("kalman"),
    entry_points: &["kalman_step"],
    slots: &[
        slot(0, "params", Access::Uniform),
        slot(1, "systems", Access::Read),
        slot(2, "system_of", Access::Read),
        slot(3, "state_in", Access::Read),
        slot(4, "obs_index", Access::Read),
        slot(5, "obs_value", Access::Read),
        slot(6, "state_out", Access::ReadWrite),
        slot(7, "work", Access::ReadWrite),
        slot(8, "innovations", Access::ReadWrite),
    ],
};

pub const KERNELS: &[Kernel] = &[
    RNG,
    GAUSS_LOGPDF,
    LOGSUMEXP,
    RESAMPLE,
    FASTSLAM,
    TABLE_OPS,
    MOMENTS,
    LOOPY_BP,
    CLOSEST_POINT,
    GEODESIC,
    PART_COST,
    KALMAN,
    SEGMENT_ASSIGN,
    BEAM_PASS,
];

/// Every library file (validated on its own as well).
pub const LIBRARIES: &[WgslFile] = &[PHILOX_WGSL, SLAM_MODEL_WGSL];
