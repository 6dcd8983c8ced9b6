//! bel's C ABI (`libbelc`, declared by `include/bel.h`): read a network of any format bel
//! reads, build an engine, and ask for exact marginals and log P(evidence) of one case or of
//! a batch, with evidence as state indices; read a hybrid DBN and track batches of sequences
//! with it ([`hybrid`]). Every call returns a [`BelStatus`]; after a
//! failure [`bel_last_error`] gives the message the CLI would print, per thread. Handles are
//! opaque and freed by their `_free` function; a null handle or pointer is an error, never a
//! crash, and no panic crosses the boundary.

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use bel::pgm::infer::junction_tree::JunctionTree;
use bel::pgm::infer::query::{Method, Options, Query};
use bel::pgm::io::read_model;
use bel::pgm::model::Model;
use bel::{Backend, BelError, Engine};

pub mod hybrid;

/// What a call did.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BelStatus {
    Ok = 0,
    /// Bad input: a file, a name, a state, a size that does not fit the network.
    InvalidInput = 1,
    /// A size past one of bel's limits (`BEL_MAX_*`).
    TooLarge = 2,
    /// No adapter, or the device failed.
    Device = 3,
    /// A null handle or pointer.
    Null = 4,
    /// The evidence has probability 0.
    Impossible = 5,
    /// A bug in bel (a caught panic); the message says where.
    Internal = 6,
}

/// A discrete Bayesian network, compiled to a junction tree once.
pub struct BelNetwork {
    names: Vec<(CString, Vec<CString>)>,
    tree: JunctionTree,
}

/// Where the kernels run.
pub struct BelEngine {
    engine: Engine,
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn remember(message: String) {
    let text = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = text);
}

fn status_of(e: &BelError) -> BelStatus {
    match e {
        BelError::TooLarge { .. } => BelStatus::TooLarge,
        BelError::NoAdapter { .. }
        | BelError::MissingFeature { .. }
        | BelError::OutOfMemory(_)
        | BelError::DeviceLost(_)
        | BelError::Gpu(_) => BelStatus::Device,
        _ => BelStatus::InvalidInput,
    }
}

/// Runs `f`, turning its error or panic into a status and the thread's last error.
fn guard(f: impl FnOnce() -> Result<(), (BelStatus, String)>) -> BelStatus {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => BelStatus::Ok,
        Ok(Err((status, message))) => {
            remember(message);
            status
        }
        Err(panic) => {
            let what =
                panic.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| panic.downcast_ref::<String>().cloned());
            remember(format!("internal error: {}", what.unwrap_or_else(|| "a panic".into())));
            BelStatus::Internal
        }
    }
}

fn bel_error(e: BelError) -> (BelStatus, String) {
    (status_of(&e), e.detail())
}

fn null(what: &str) -> (BelStatus, String) {
    (BelStatus::Null, format!("{what} is null"))
}

/// A C string argument as UTF-8.
///
/// # Safety
/// `s` is null or a NUL-terminated string.
unsafe fn text<'a>(s: *const c_char, what: &str) -> Result<&'a str, (BelStatus, String)> {
    if s.is_null() {
        return Err(null(what));
    }
    // SAFETY: the caller passes a NUL-terminated string.
    unsafe { CStr::from_ptr(s) }.to_str().map_err(|_| (BelStatus::InvalidInput, format!("{what} is not UTF-8")))
}

/// The message of this thread's last failed call (empty when none failed). Valid until the
/// thread's next failing call; do not free it.
#[unsafe(no_mangle)]
pub extern "C" fn bel_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// Reads the discrete Bayesian network in `path` (BIF, XMLBIF, Hugin .net or bel's JSON,
/// optionally .gz) and compiles it; `*out` receives the handle.
///
/// # Safety
/// `path` is a NUL-terminated string and `out` a valid pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_network_open(path: *const c_char, out: *mut *mut BelNetwork) -> BelStatus {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: the caller passes a NUL-terminated string.
        let path = unsafe { text(path, "path") }?;
        let model = read_model(Path::new(path)).map_err(bel_error)?;
        let Model::Discrete(net) = &model else {
            return Err((BelStatus::InvalidInput, format!("{path}: the C ABI takes discrete Bayesian networks")));
        };
        let c = |s: &str| CString::new(s).map_err(|_| (BelStatus::InvalidInput, format!("{path}: a name holds NUL")));
        let names = net
            .variables
            .iter()
            .map(|v| Ok((c(&v.name)?, v.states.iter().map(|s| c(s)).collect::<Result<_, _>>()?)))
            .collect::<Result<_, _>>()?;
        let query = Query::new(&model, Method::Exact, Options::default()).map_err(bel_error)?;
        let tree = query.junction_tree().expect("a discrete network compiles to a junction tree").clone();
        // SAFETY: `out` was checked non-null.
        unsafe { *out = Box::into_raw(Box::new(BelNetwork { names, tree })) };
        Ok(())
    })
}

/// Frees a network (null is ignored).
///
/// # Safety
/// `net` is null or a handle from [`bel_network_open`] not yet freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_network_free(net: *mut BelNetwork) {
    if !net.is_null() {
        // SAFETY: the handle came from Box::into_raw and is freed once.
        drop(unsafe { Box::from_raw(net) });
    }
}

/// # Safety
/// `net` is null or a live handle.
unsafe fn network<'a>(net: *const BelNetwork) -> Result<&'a BelNetwork, (BelStatus, String)> {
    // SAFETY: a live handle points to a BelNetwork.
    unsafe { net.as_ref() }.ok_or_else(|| null("network"))
}

/// The number of variables (0 for a null handle).
///
/// # Safety
/// `net` is null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_network_variables(net: *const BelNetwork) -> usize {
    // SAFETY: as documented.
    unsafe { net.as_ref() }.map_or(0, |n| n.names.len())
}

/// The number of states of variable `v` (0 when out of range or null).
///
/// # Safety
/// `net` is null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_network_states(net: *const BelNetwork, v: usize) -> usize {
    // SAFETY: as documented.
    unsafe { net.as_ref() }.and_then(|n| n.names.get(v)).map_or(0, |(_, s)| s.len())
}

/// The name of variable `v`, or of its state `s` when `s` is not `SIZE_MAX`; null when out
/// of range. Valid while the network lives.
///
/// # Safety
/// `net` is null or a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_network_name(net: *const BelNetwork, v: usize, s: usize) -> *const c_char {
    // SAFETY: as documented.
    let Some((name, states)) = unsafe { net.as_ref() }.and_then(|n| n.names.get(v)) else {
        return std::ptr::null();
    };
    if s == usize::MAX { name.as_ptr() } else { states.get(s).map_or(std::ptr::null(), |c| c.as_ptr()) }
}

/// The index of the variable named `name`, in `*out`.
///
/// # Safety
/// `net` is a live handle, `name` a NUL-terminated string, `out` a valid pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_network_find(net: *const BelNetwork, name: *const c_char, out: *mut usize) -> BelStatus {
    guard(|| {
        // SAFETY: as documented.
        let (n, name) = unsafe { (network(net)?, text(name, "name")?) };
        let v = n
            .names
            .iter()
            .position(|(v, _)| v.to_str() == Ok(name))
            .ok_or_else(|| (BelStatus::InvalidInput, format!("unknown variable {name:?}")))?;
        // SAFETY: as documented.
        unsafe { out.as_mut() }.map(|o| *o = v).ok_or_else(|| null("out"))
    })
}

/// An engine: `backend` is `"cpu"`, `"gpu"`, `"auto"`, or null for `BEL_BACKEND` (else
/// auto).
///
/// # Safety
/// `backend` is null or a NUL-terminated string; `out` a valid pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_engine_new(backend: *const c_char, out: *mut *mut BelEngine) -> BelStatus {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        let b = if backend.is_null() {
            Backend::from_env().map_err(bel_error)?
        } else {
            // SAFETY: as documented.
            unsafe { text(backend, "backend") }?.parse().map_err(bel_error)?
        };
        let engine = Engine::new(b).map_err(bel_error)?;
        // SAFETY: `out` was checked non-null.
        unsafe { *out = Box::into_raw(Box::new(BelEngine { engine })) };
        Ok(())
    })
}

/// Frees an engine (null is ignored).
///
/// # Safety
/// `engine` is null or a handle from [`bel_engine_new`] not yet freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_engine_free(engine: *mut BelEngine) {
    if !engine.is_null() {
        // SAFETY: the handle came from Box::into_raw and is freed once.
        drop(unsafe { Box::from_raw(engine) });
    }
}

/// Exact marginals of `cases` evidence cases. `evidence` holds `cases x variables` state
/// indices, row by row, -1 where a variable is unobserved. `marginals` receives, per case,
/// every variable's states in the network's order (`cases x` the sum of the state counts
/// entries; `marginals_len` says how many it holds), `log_prob_evidence` one value per case.
/// A case whose evidence has probability 0 gets `-INFINITY` and zero marginals, and the call
/// returns [`BelStatus::Impossible`] after filling every case. `engine` may be null (the CPU).
///
/// # Safety
/// The handles are live or null; `evidence` holds `cases x variables` entries, `marginals`
/// `marginals_len` and `log_prob_evidence` `cases`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn bel_infer(
    net: *const BelNetwork,
    engine: *const BelEngine,
    evidence: *const i64,
    cases: usize,
    marginals: *mut f64,
    marginals_len: usize,
    log_prob_evidence: *mut f64,
) -> BelStatus {
    let mut impossible = false;
    let status = guard(|| {
        // SAFETY: as documented.
        let n = unsafe { network(net)? };
        let cards: Vec<usize> = n.names.iter().map(|(_, s)| s.len()).collect();
        let per_case: usize = cards.iter().sum();
        if cases > 0 && (evidence.is_null() || marginals.is_null() || log_prob_evidence.is_null()) {
            return Err(null("evidence, marginals or log_prob_evidence"));
        }
        let need =
            cases.checked_mul(per_case).ok_or_else(|| (BelStatus::TooLarge, "cases x states overflows".into()))?;
        if marginals_len < need {
            return Err((
                BelStatus::InvalidInput,
                format!("marginals holds {marginals_len} entries; {cases} cases need {need}"),
            ));
        }
        // SAFETY: the caller passes `cases x variables` entries.
        let rows = unsafe { std::slice::from_raw_parts(evidence, cases * cards.len()) };
        let batch = if cases == 0 { Vec::new() } else { n.tree.index_cases(rows).map_err(bel_error)? };
        // SAFETY: as documented.
        let cpu = Engine::cpu();
        let e = unsafe { engine.as_ref() }.map_or(&cpu, |e| &e.engine);
        let results = n.tree.calibrate_batch(e, &batch).map_err(bel_error)?;
        // SAFETY: the caller passes buffers of the documented sizes.
        let (out, logs) = unsafe {
            (std::slice::from_raw_parts_mut(marginals, need), std::slice::from_raw_parts_mut(log_prob_evidence, cases))
        };
        out.fill(0.0);
        for (i, r) in results.iter().enumerate() {
            match r {
                Some(cal) => {
                    logs[i] = cal.log_prob_evidence;
                    let mut at = i * per_case;
                    for p in &cal.marginals {
                        out[at..at + p.len()].copy_from_slice(p);
                        at += p.len();
                    }
                }
                None => {
                    logs[i] = f64::NEG_INFINITY;
                    impossible = true;
                }
            }
        }
        Ok(())
    });
    if status == BelStatus::Ok && impossible {
        remember("the evidence of some case is impossible: P(evidence) = 0".into());
        return BelStatus::Impossible;
    }
    status
}
