//! The contract between the WGSL and the Rust twins: every module parses and validates with
//! naga, every WGSL struct has a Rust Pod type of the same name with the same size and field
//! offsets, and constants written on both sides agree.

use std::collections::BTreeMap;
use std::mem::{offset_of, size_of};

use bel_kernels::{
    KERNELS, LIBRARIES, beam_pass, closest_point, fastslam, gauss_logpdf, geodesic, kalman, logsumexp, loopy_bp,
    moments, part_cost, philox, resample, rng, segment_assign, table_ops,
};

/// (size, [(field, offset)]) of a Rust struct.
type RustLayout = (usize, Vec<(&'static str, usize)>);

macro_rules! layout {
    ($map:ident, $ty:path, $name:literal { $($field:ident),* $(,)? }) => {
        $map.insert($name, (size_of::<$ty>(), vec![$((stringify!($field), offset_of!($ty, $field))),*]));
    };
}

fn rust_layouts() -> BTreeMap<&'static str, RustLayout> {
    let mut m = BTreeMap::new();
    layout!(m, rng::RngParams, "RngParams" {
        key_lo, key_hi, stream, counter_lo, counter_hi, first_block, blocks, len
    });
    layout!(m, gauss_logpdf::GaussParams, "GaussParams" { count, dim, pad0, pad1 });
    layout!(m, gauss_logpdf::GaussLogPdf, "GaussLogPdf" { logpdf, status });
    layout!(m, logsumexp::LseParams, "LseParams" { count, pad0, pad1, pad2 });
    layout!(m, logsumexp::LseState, "LseState" { max, sum, sum_sq, invalid });
    layout!(m, logsumexp::NormalizeParams, "NormalizeParams" { count, log_total, pad0, pad1 });
    layout!(m, resample::ScanParams, "ScanParams" { count, pad0, pad1, pad2 });
    layout!(m, resample::SearchParams, "SearchParams" {
        count, first_output, step_hi, step_lo, key_lo, key_hi, stream, counter_lo, counter_hi,
        stratified, cum_len, cum_base, particle_base, pad0, pad1, pad2
    });
    layout!(m, fastslam::SlamParams, "SlamParams" {
        particles, first_particle, n_controls, n_obs, max_cand, model, algo, first_control, veh_l, veh_h,
        veh_a, veh_b, sigma_u1, sigma_u2, sigma_r, sigma_b, new_loglik, new_weight, pad2, pad3, key_lo,
        key_hi, counter_lo, counter_hi
    });
    layout!(m, fastslam::SlamPose, "SlamPose" { x, y, theta, pad0, cov, pad1, pad2 });
    layout!(m, fastslam::SlamControl, "SlamControl" { u1, u2, dt, pad0 });
    layout!(m, fastslam::SlamObs, "SlamObs" { range, bearing, pad0, pad1 });
    layout!(m, fastslam::SlamLandmark, "SlamLandmark" { x, y, cxx, cxy, cyy, id, pad0, pad1 });
    layout!(m, table_ops::TableOp, "TableOp" {
        cases, arena_len, message_len, log_len, clique, sep_len, comp_len, base_at, comp_at, message, divisor, log_slot
    });
    layout!(m, fastslam::SlamAssoc, "SlamAssoc" { id, slot, loglik, x, y, cxx, cxy, cyy });
    layout!(m, moments::MomentsParams, "MomentsParams" { count, dim, classes, points, lanes, pad0, pad1, pad2 });
    layout!(m, moments::MomentsComponent, "MomentsComponent" { family, observed });
    layout!(m, loopy_bp::BpParams, "BpParams" { edges, labels, damping, missing_pair, pair_cap, pad0, pad1, pad2 });
    layout!(m, loopy_bp::BpEdge, "BpEdge" { src, dst, rev, table, dist, weight, pad0, pad1 });
    layout!(m, geodesic::GeoParams, "GeoParams" { vertices, sources, pad0, pad1 });
    layout!(m, closest_point::ClosestParams, "ClosestParams" { count, pad0, pad1, pad2 });
    layout!(m, closest_point::BvhNode, "BvhNode" { min, count, max, index });
    layout!(m, closest_point::BvhTriangle, "BvhTriangle" { v0, face, v1, pad0, v2, pad1 });
    layout!(m, closest_point::ClosestQuery, "ClosestQuery" { p, pad });
    layout!(m, closest_point::ClosestHit, "ClosestHit" { point, face, dist_sq, pad0, pad1, pad2 });
    layout!(m, part_cost::PartCostParams, "PartCostParams" { vertices, parts, instances, pad });
    layout!(m, part_cost::Rigid, "Rigid" { r0, r1, r2 });
    layout!(m, kalman::KalmanParams, "KalmanParams" { items, dim, observed, first });
    layout!(m, segment_assign::AssignParams, "AssignParams" { points, segments, inv_two_var, log_clutter });
    layout!(m, segment_assign::Assignment, "Assignment" { segment, resp, dist_sq, pad });
    layout!(m, beam_pass::PassParams, "PassParams" { beams, segments, margin, pad });
    layout!(m, beam_pass::Beam, "Beam" { origin, dir, range, visit, pad0, pad1 });
    layout!(m, beam_pass::PassSegment, "PassSegment" { a, b, offset, bins, pad0, pad1 });
    m
}

fn parse_and_validate(name: &str, source: &str) -> naga::Module {
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{name}: WGSL parse error:\n{}", e.emit_to_string(source)));
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: naga validation error:\n{}", e.emit_to_string(source)));
    module
}

#[test]
fn every_module_parses_and_validates() {
    for lib in LIBRARIES {
        parse_and_validate(lib.name, lib.source);
    }
    for k in KERNELS {
        let module = parse_and_validate(k.name, &k.source());
        let entries: Vec<&str> = module.entry_points.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(entries, k.entry_points, "{}: entry points in the table vs the WGSL", k.name);
    }
}

/// Structs the host shares with a module: those of its bound (uniform or storage) globals,
/// directly or as array elements. Function-local structs need no Rust twin.
fn shared_structs(module: &naga::Module) -> Vec<naga::Handle<naga::Type>> {
    let mut out = Vec::new();
    for (_, var) in module.global_variables.iter() {
        if var.binding.is_none() {
            continue;
        }
        let mut ty = var.ty;
        if let naga::TypeInner::Array { base, .. } = module.types[ty].inner {
            ty = base;
        }
        if matches!(module.types[ty].inner, naga::TypeInner::Struct { .. }) && !out.contains(&ty) {
            out.push(ty);
        }
    }
    out
}

#[test]
fn every_shared_wgsl_struct_matches_its_rust_twin() {
    let rust = rust_layouts();
    let mut seen = Vec::new();
    for k in KERNELS {
        let module = parse_and_validate(k.name, &k.source());
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        for handle in shared_structs(&module) {
            let ty = &module.types[handle];
            let naga::TypeInner::Struct { members, span } = &ty.inner else {
                unreachable!("shared_structs returns structs")
            };
            let name = ty.name.clone().expect("named struct");
            let (size, fields) =
                rust.get(name.as_str()).unwrap_or_else(|| panic!("{}: WGSL struct {name} has no Rust layout", k.name));
            assert_eq!(*span as usize, *size, "{name}: WGSL span vs Rust size");
            assert_eq!(layouter[handle].size as usize, *size, "{name}: naga size");
            let wgsl: Vec<(String, usize)> =
                members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize)).collect();
            let rust_fields: Vec<(String, usize)> = fields.iter().map(|(f, o)| (f.to_string(), *o)).collect();
            assert_eq!(wgsl, rust_fields, "{name}: field names and offsets");
            seen.push(name);
        }
    }
    for name in rust.keys() {
        assert!(seen.iter().any(|s| s == name), "Rust layout {name} has no WGSL struct");
    }
}

/// Integer constants in a WGSL `const NAME ... = ...;` declaration, in order.
fn wgsl_integers(source: &str, name: &str) -> Vec<i64> {
    let start = source.find(&format!("const {name}")).unwrap_or_else(|| panic!("no const {name}"));
    let decl = &source[start..start + source[start..].find(';').unwrap()];
    let value = &decl[decl.find('=').unwrap() + 1..];
    let value = value.find('(').map_or(value, |p| &value[p + 1..]);
    value
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|t| !t.is_empty() && t.chars().next().unwrap().is_ascii_digit())
        .map(|t| {
            let t = t.trim_end_matches(['u', 'i']);
            match t.strip_prefix("0x") {
                Some(h) => i64::from_str_radix(h, 16).unwrap(),
                None => t.parse().unwrap(),
            }
        })
        .collect()
}

#[test]
fn constants_agree_across_the_two_sides() {
    let src = bel_kernels::PHILOX_WGSL.source;
    let atan: Vec<i64> = philox::CORDIC_ATAN.iter().map(|&v| i64::from(v)).collect();
    assert_eq!(wgsl_integers(src, "CORDIC_ATAN"), atan);
    assert_eq!(wgsl_integers(src, "CORDIC_K_Q30"), vec![i64::from(philox::CORDIC_K_Q30)]);
    assert_eq!(wgsl_integers(src, "TWO_LN2_Q30"), vec![i64::from(philox::TWO_LN2_Q30)]);
    assert_eq!(wgsl_integers(src, "PHILOX_M0"), vec![i64::from(philox::PHILOX_M0)]);
    assert_eq!(wgsl_integers(src, "PHILOX_M1"), vec![i64::from(philox::PHILOX_M1)]);
    assert_eq!(wgsl_integers(src, "PHILOX_W0"), vec![i64::from(philox::PHILOX_W0)]);
    assert_eq!(wgsl_integers(src, "PHILOX_W1"), vec![i64::from(philox::PHILOX_W1)]);
    assert_eq!(wgsl_integers(gauss_logpdf_src(), "STATUS_NONFINITE"), vec![16]);
    assert_eq!(gauss_logpdf::STATUS_NONFINITE, 16);
    let tables = bel_kernels::TABLE_OPS.file.source;
    assert_eq!(wgsl_integers(tables, "WG"), vec![table_ops::WG as i64]);
    assert_eq!(wgsl_integers(tables, "NONE"), vec![i64::from(table_ops::NONE)]);
    assert_eq!(wgsl_integers(tables, "SCRATCH"), vec![table_ops::SCRATCH as i64]);
    assert!(tables.contains(&format!("const LOG_ZERO: f32 = {:.1e};", table_ops::LOG_ZERO)));
    assert!(tables.contains(&format!("array<f32, {}>", table_ops::WG)));
    let mom = bel_kernels::MOMENTS.file.source;
    for (name, value) in [
        ("WG", moments::WG),
        ("MAX_DIM", moments::MAX_DIM),
        ("MAX_CLASSES", moments::MAX_CLASSES),
        ("ACC", moments::ACC),
        ("OUT_STRIDE", moments::OUT_STRIDE),
        ("OUT_MEAN", moments::OUT_MEAN),
        ("OUT_COV", moments::OUT_COV),
        ("STATUS_NONFINITE", moments::STATUS_NONFINITE as usize),
        ("STATUS_NONPOSITIVE", moments::STATUS_NONPOSITIVE as usize),
    ] {
        assert_eq!(wgsl_integers(mom, name), vec![value as i64], "moments {name}");
    }
    assert!(mom.contains(&format!("@workgroup_size({})", moments::WG)));
    assert_eq!(
        [1, 64, 65, 128, 129, 4096].map(moments::lanes_per_component),
        [1, 1, 2, 2, 4, moments::WG],
        "lanes per component"
    );
    assert!(mom.contains(&format!("var<workgroup> sh_acc: array<f32, {}>;", moments::WG * moments::ACC)));
    assert!(mom.contains(&format!("var acc: array<f32, {}>;", moments::ACC)));
    assert!(mom.contains(&format!("var res: array<f32, {}>;", moments::OUT_STRIDE)));
    assert!(mom.contains(&format!("const NEG_BIG: f32 = {:.1e};", moments::NEG_BIG)));
    let bp = bel_kernels::LOOPY_BP.file.source;
    assert_eq!(wgsl_integers(bp, "WG"), vec![loopy_bp::WG as i64]);
    assert_eq!(wgsl_integers(bp, "NONE"), vec![i64::from(loopy_bp::NONE)]);
    assert!(bp.contains(&format!("@workgroup_size({})", loopy_bp::WG)));
    assert!(bp.contains(&format!("var<workgroup> sh_h: array<f32, {}>;", loopy_bp::WG)));
    assert!(bp.contains(&format!("const BIG: f32 = {:.1e};", loopy_bp::BIG)));
    let cp = bel_kernels::CLOSEST_POINT.file.source;
    assert_eq!(wgsl_integers(cp, "STACK"), vec![closest_point::STACK as i64]);
    assert_eq!(wgsl_integers(cp, "NO_FACE"), vec![i64::from(closest_point::NO_FACE)]);
    assert!(cp.contains(&format!("@workgroup_size({})", closest_point::WG)));
    assert!(cp.contains(&format!("var stack: array<u32, {}>;", closest_point::STACK)));
    assert!(bel_kernels::PART_COST.file.source.contains(&format!("@workgroup_size({})", part_cost::WG)));
    assert!(bel_kernels::BEAM_PASS.file.source.contains(&format!("@workgroup_size({})", beam_pass::WG)));
    let sa = bel_kernels::SEGMENT_ASSIGN.file.source;
    assert!(sa.contains(&format!("@workgroup_size({})", segment_assign::WG)));
    assert_eq!(wgsl_integers(sa, "NONE"), vec![i64::from(segment_assign::NONE)]);
    let geo = bel_kernels::GEODESIC.file.source;
    assert!(geo.contains(&format!("@workgroup_size({})", geodesic::WG)));
    let kf = bel_kernels::KALMAN.file.source;
    assert_eq!(wgsl_integers(kf, "WG"), vec![i64::from(kalman::WG)]);
    assert_eq!(wgsl_integers(kf, "MAX_DIM"), vec![kalman::MAX_DIM as i64]);
    assert_eq!(wgsl_integers(kf, "EMPTY"), vec![i64::from(kalman::EMPTY)]);
    assert!(kf.contains("@workgroup_size(64)"));
}

fn gauss_logpdf_src() -> &'static str {
    bel_kernels::GAUSS_LOGPDF.file.source
}

/// Every kernel's declared slots are the module's group-0 bindings: the same indices, names
/// and address spaces (uniform, storage read, storage read-write), so the runtime's check of
/// each recorded binding against the slots is a check against the WGSL.
#[test]
fn every_kernel_s_slots_are_its_wgsl_bindings() {
    use bel_kernels::Access;
    for k in KERNELS {
        let module = parse_and_validate(k.name, &k.source());
        let mut declared: Vec<(u32, String, Access)> = module
            .global_variables
            .iter()
            .filter_map(|(_, gv)| {
                let rb = gv.binding.as_ref()?;
                assert_eq!(rb.group, 0, "{}: {:?} is outside group 0", k.name, gv.name);
                let access = match gv.space {
                    naga::AddressSpace::Uniform => Access::Uniform,
                    naga::AddressSpace::Storage { access } if access.contains(naga::StorageAccess::STORE) => {
                        Access::ReadWrite
                    }
                    naga::AddressSpace::Storage { .. } => Access::Read,
                    other => panic!("{}: {:?} in unexpected space {other:?}", k.name, gv.name),
                };
                Some((rb.binding, gv.name.clone().unwrap_or_default(), access))
            })
            .collect();
        declared.sort_by_key(|d| d.0);
        let slots: Vec<(u32, String, Access)> =
            k.slots.iter().map(|s| (s.binding, s.name.to_string(), s.access)).collect();
        assert_eq!(slots, declared, "{}: the slots table and the WGSL disagree", k.name);
        assert!(k.slots.windows(2).all(|w| w[0].binding < w[1].binding), "{}: slots not ascending", k.name);
    }
}
