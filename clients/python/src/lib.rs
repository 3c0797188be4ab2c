//! `fimrh._core`: fimrh's numerical core as a Python extension, in process. It wraps
//! `fimrh-core` and adds no numerics of its own: every number comes from the same functions the
//! CLI calls (`fimrh sim`, `fimrh estimate`, `fimrh plan`), so it has the same bits. Arrays go
//! in as anything numpy reads as float64 and come out as read-only numpy arrays; a parameter
//! row is (γ, K, s_x, s_y, s_z). Long calls release the GIL. The Python face (docstrings for
//! the package, type stubs) is `fimrh/__init__.py` and `fimrh/_core.pyi`.

use fimrh_core::closed_loop::{self, EstimatorRole};
use fimrh_core::config::{self, Config};
use fimrh_core::estimate::Positions;
use fimrh_core::fisher::{self, Block, Criterion};
use fimrh_core::model::{NodeParams, PARAMS};
use fimrh_core::nalgebra::Vector3;
use fimrh_core::plan::{self, Method, PlanProblem};
use fimrh_core::problem_file;
use fimrh_core::scenario::World;
use fimrh_core::settings;
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::prelude::*;
use numpy::{AllowTypeChange, PyArrayDyn, PyArrayLikeDyn};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use rand::SeedableRng;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

create_exception!(
    fimrh,
    InvalidInput,
    PyValueError,
    "An input fimrh refuses (a config, an array's shape or values, a planner setting); the \
     message names it, as the CLI's does."
);
create_exception!(
    fimrh,
    PlanFailed,
    PyRuntimeError,
    "A planning step or a simulation that could not go on (every move leaves the envelope, the \
     numbers overflow f64)."
);

fn invalid(message: impl std::fmt::Display) -> PyErr {
    InvalidInput::new_err(message.to_string())
}

type Array<'py> = PyArrayLikeDyn<'py, f64, AllowTypeChange>;
type Out = Py<PyArrayDyn<f64>>;

/// A read-only numpy array of `shape` holding `data` (C order).
fn array(py: Python<'_>, shape: &[usize], data: Vec<f64>) -> PyResult<Out> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| PyRuntimeError::new_err(format!("array of shape {shape:?}: {e}")))?
        .into_pyarray(py);
    let kwargs = PyDict::new(py);
    kwargs.set_item("write", false)?;
    a.call_method("setflags", (), Some(&kwargs))?;
    Ok(a.unbind())
}

/// One dimension an input array must have: a given length, or any length, by its name.
#[derive(Debug, Clone, Copy)]
enum Dim {
    Is(usize),
    Any(&'static str),
}

use Dim::{Any, Is};

fn shape_text(dims: impl Iterator<Item = String>) -> String {
    let d: Vec<String> = dims.collect();
    if d.len() == 1 {
        format!("({},)", d[0])
    } else {
        format!("({})", d.join(", "))
    }
}

/// The values of `a` in C order, after checking its shape against `want` and that every value
/// is finite.
fn values(a: &Array<'_>, what: &str, want: &[Dim], meaning: &str) -> PyResult<Vec<f64>> {
    let view = a.as_array();
    let shape = view.shape();
    let fits = shape.len() == want.len()
        && shape.iter().zip(want).all(|(&n, w)| match w {
            Is(w) => *w == n,
            Any(_) => true,
        });
    if !fits {
        let wanted = shape_text(want.iter().map(|w| match w {
            Is(n) => n.to_string(),
            Any(name) => name.to_string(),
        }));
        let got = shape_text(shape.iter().map(|n| n.to_string()));
        return Err(invalid(format!(
            "{what}: must have shape {wanted} ({meaning}), got {got}"
        )));
    }
    let v: Vec<f64> = view.iter().copied().collect();
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(invalid(format!(
            "{what}: every value must be finite, got {} at flat index {i}",
            v[i]
        )));
    }
    Ok(v)
}

fn params_of(a: &Array<'_>, what: &str) -> PyResult<Vec<NodeParams>> {
    let v = values(
        a,
        what,
        &[Any("n"), Is(PARAMS)],
        "γ, K, s_x, s_y, s_z per sensor",
    )?;
    Ok(v.chunks_exact(PARAMS).map(row_params).collect())
}

fn row_params(r: &[f64]) -> NodeParams {
    NodeParams {
        gamma: r[0],
        k: r[1],
        position: Vector3::new(r[2], r[3], r[4]),
    }
}

fn params_row(p: &NodeParams) -> [f64; PARAMS] {
    [p.gamma, p.k, p.position.x, p.position.y, p.position.z]
}

fn positions_of(a: &Array<'_>, what: &str) -> PyResult<Vec<Vector3<f64>>> {
    let v = values(a, what, &[Any("m"), Is(3)], "x, y, z per position")?;
    let out: Vec<Vector3<f64>> = v
        .chunks_exact(3)
        .map(|r| Vector3::new(r[0], r[1], r[2]))
        .collect();
    if let Some((i, x)) = out
        .iter()
        .enumerate()
        .find(|(_, x)| x.iter().any(|c| c.abs() > config::MAX_POSITION))
    {
        return Err(invalid(format!(
            "{what}[{i}]: every coordinate must be in [-{m}, {m}] m, got {:?}",
            [x.x, x.y, x.z],
            m = config::MAX_POSITION
        )));
    }
    Ok(out)
}

fn blocks_of(a: &Array<'_>, what: &str, n: Option<usize>) -> PyResult<Vec<Block>> {
    let v = values(
        a,
        what,
        &[n.map_or(Any("n"), Is), Is(PARAMS), Is(PARAMS)],
        "a 5×5 information block per sensor",
    )?;
    Ok(v.chunks_exact(PARAMS * PARAMS)
        .map(Block::from_row_slice)
        .collect())
}

fn block_values(blocks: &[Block]) -> Vec<f64> {
    let mut out = Vec::with_capacity(blocks.len() * PARAMS * PARAMS);
    for b in blocks {
        for i in 0..PARAMS {
            for j in 0..PARAMS {
                out.push(b[(i, j)]);
            }
        }
    }
    out
}

fn noise_of(a: &Array<'_>, n: usize) -> PyResult<Vec<f64>> {
    let v = values(a, "noise_var", &[Is(n)], "one variance (dB²) per sensor")?;
    for (j, &x) in v.iter().enumerate() {
        config::limits::NOISE_VAR
            .check(x)
            .map_err(|e| invalid(format!("noise_var[{j}]: {e}")))?;
    }
    Ok(v)
}

fn method_of(name: &str) -> PyResult<Method> {
    Method::from_name(name).ok_or_else(|| {
        let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
        invalid(format!(
            "method: unknown method `{name}`, expected one of {}",
            names.join(", ")
        ))
    })
}

/// The method named (`None`: the config's).
fn method_or(name: Option<&str>, config: &Config) -> PyResult<Method> {
    name.map_or(Ok(config.planner.method), method_of)
}

fn criterion_of(name: &str) -> PyResult<Criterion> {
    [
        Criterion::AOptimal,
        Criterion::DOptimal,
        Criterion::EOptimal,
    ]
    .into_iter()
    .find(|c| c.name() == name)
    .ok_or_else(|| {
        invalid(format!(
            "criterion: unknown criterion `{name}`, expected a_optimal, d_optimal or e_optimal"
        ))
    })
}

/// Run `f` on a pool of `threads` threads (the global pool when `None`), as `fimrh plan
/// --threads` does. A pool is made once per size and kept, as a CLI process keeps its one.
fn on_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> PyResult<T> {
    static POOLS: Mutex<BTreeMap<usize, Arc<rayon::ThreadPool>>> = Mutex::new(BTreeMap::new());
    let Some(n) = threads else {
        return Ok(f());
    };
    if n == 0 || n > MAX_THREADS {
        return Err(invalid(format!(
            "threads: must be in 1..={MAX_THREADS}, got {n}"
        )));
    }
    let pool = {
        let mut pools = POOLS
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        match pools.get(&n) {
            Some(p) => Arc::clone(p),
            None => {
                let p = rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map(Arc::new)
                    .map_err(|e| {
                        PyRuntimeError::new_err(format!("cannot start the thread pool: {e}"))
                    })?;
                pools.insert(n, Arc::clone(&p));
                p
            }
        }
    };
    Ok(pool.install(f))
}

/// Most threads a call may ask for.
const MAX_THREADS: usize = 1024;

// ---------------------------------------------------------------------------------------------
// Config

/// A validated fimrh configuration (the TOML of `fimrh config`).
#[pyclass(name = "Config", module = "fimrh", frozen, eq)]
#[derive(Debug, Clone, PartialEq)]
struct PyConfig {
    inner: Config,
}

#[pymethods]
impl PyConfig {
    /// The embedded paper configuration (config/paper.toml).
    #[staticmethod]
    fn paper() -> Self {
        Self {
            inner: Config::paper(),
        }
    }

    /// Parse and validate TOML text.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        Config::from_toml(text)
            .map(|inner| Self { inner })
            .map_err(|e| invalid(format!("invalid config: {e}")))
    }

    /// Read, parse and validate a config file (the messages of `fimrh sim CONFIG`).
    #[staticmethod]
    fn from_file(path: PathBuf) -> PyResult<Self> {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| invalid(format!("cannot read config {}: {e}", path.display())))?;
        Config::from_toml(&text)
            .map(|inner| Self { inner })
            .map_err(|e| invalid(format!("invalid config {}: {e}", path.display())))
    }

    /// This config with each dotted key of `values` set (`{"planner.horizon": 3}`), validated
    /// as a config file is.
    fn with_values(&self, values: &Bound<'_, PyDict>) -> PyResult<Self> {
        let mut pairs = Vec::with_capacity(values.len());
        for (k, v) in values.iter() {
            let key: String = k
                .extract()
                .map_err(|_| invalid(format!("with_values: keys must be strings, got {k}")))?;
            let value = to_toml(&v).map_err(|m| invalid(format!("{key}: {m}")))?;
            pairs.push((key, value));
        }
        self.inner
            .with_values(&pairs)
            .map(|inner| Self { inner })
            .map_err(|e| invalid(format!("invalid config: {e}")))
    }

    /// The value at a dotted key (`"planner.horizon"`), as Python values.
    fn get<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        let table = toml::Table::try_from(&self.inner)
            .map_err(|e| PyRuntimeError::new_err(format!("the config as a table: {e}")))?;
        let mut at = &toml::Value::Table(table);
        for part in key.split('.') {
            at = at
                .get(part)
                .ok_or_else(|| invalid(format!("the config has no key `{key}`")))?;
        }
        from_toml(py, at)
    }

    /// The config as TOML text.
    fn to_toml(&self) -> PyResult<String> {
        self.inner
            .to_toml()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// The parameter box, (5, 2): low and high of γ, K, s_x, s_y, s_z.
    #[getter]
    fn ranges(&self, py: Python<'_>) -> PyResult<Out> {
        let r = self.inner.ranges();
        array(
            py,
            &[PARAMS, 2],
            r.iter().flat_map(|&(a, b)| [a, b]).collect(),
        )
    }

    /// The prior information block of the parameter box, (5, 5) (the one the estimator adds
    /// where `estimator.prior` is true).
    #[getter]
    fn prior(&self, py: Python<'_>) -> PyResult<Out> {
        let b = fisher::uniform_prior(&self.inner.ranges());
        array(py, &[PARAMS, PARAMS], block_values(&[b]))
    }

    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps
    }

    #[getter]
    fn sensors(&self) -> usize {
        self.inner.world.sensors
    }

    #[getter]
    fn agents(&self) -> usize {
        self.inner.agents.len()
    }

    #[getter]
    fn realizations(&self) -> usize {
        self.inner.realizations
    }

    #[getter]
    fn method(&self) -> &'static str {
        self.inner.planner.method.name()
    }

    fn __repr__(&self) -> String {
        let c = &self.inner;
        format!(
            "Config(method={:?}, horizon={}, steps={}, sensors={}, agents={}, seed={})",
            c.planner.method.name(),
            c.planner.horizon,
            c.steps,
            c.world.sensors,
            c.agents.len(),
            c.seed
        )
    }
}

fn to_toml(v: &Bound<'_, PyAny>) -> Result<toml::Value, String> {
    let text = |e: PyErr| e.to_string();
    if v.is_instance_of::<PyBool>() {
        return v.extract().map(toml::Value::Boolean).map_err(text);
    }
    if v.is_instance_of::<PyInt>() {
        return v.extract().map(toml::Value::Integer).map_err(text);
    }
    if v.is_instance_of::<PyFloat>() {
        return v.extract().map(toml::Value::Float).map_err(text);
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(toml::Value::String(s.to_string()));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, x) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| format!("table keys must be strings, got {k}"))?;
            t.insert(key, to_toml(&x)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v
            .try_iter()
            .map_err(text)?
            .map(|x| x.map_err(text).and_then(|x| to_toml(&x)))
            .collect::<Result<_, _>>()?;
        return Ok(toml::Value::Array(items));
    }
    // numpy arrays and scalars: as the Python values they hold.
    if v.hasattr("tolist").unwrap_or(false) {
        return to_toml(&v.call_method0("tolist").map_err(text)?);
    }
    let type_name = v
        .get_type()
        .name()
        .map_or_else(|_| "?".to_string(), |n| n.to_string());
    Err(format!(
        "a config value must be a bool, int, float, str, list or dict, got {type_name}"
    ))
}

fn from_toml<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(x) => x.into_pyobject(py)?.into_any(),
        toml::Value::String(s) => s.into_pyobject(py)?.into_any(),
        toml::Value::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
        toml::Value::Array(a) => {
            let items: Vec<Bound<'py, PyAny>> = a
                .iter()
                .map(|x| from_toml(py, x))
                .collect::<PyResult<_>>()?;
            PyList::new(py, items)?.into_any()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, from_toml(py, x)?)?;
            }
            d.into_any()
        }
    })
}

// ---------------------------------------------------------------------------------------------
// The world and the model

/// One realization's world: the true sensors and the agents, measuring from the run's seeded
/// noise stream as `fimrh sim` does.
#[pyclass(name = "World", module = "fimrh")]
#[derive(Debug)]
struct PyWorld {
    inner: World,
}

fn check_realization(config: &Config, realization: usize) -> PyResult<()> {
    if realization >= config.realizations {
        return Err(invalid(format!(
            "realization {realization} is out of range: the config has realizations = {}",
            config.realizations
        )));
    }
    Ok(())
}

#[pymethods]
impl PyWorld {
    #[new]
    #[pyo3(signature = (config, realization = 0))]
    fn new(config: &PyConfig, realization: usize) -> PyResult<Self> {
        check_realization(&config.inner, realization)?;
        Ok(Self {
            inner: World::new(&config.inner, realization),
        })
    }

    /// The true parameters, (n, 5).
    #[getter]
    fn truth(&self, py: Python<'_>) -> PyResult<Out> {
        let s = self.inner.sensors();
        array(
            py,
            &[s.len(), PARAMS],
            s.iter().flat_map(|s| params_row(&s.params)).collect(),
        )
    }

    /// The sensors' noise variances (dB²), (n,).
    #[getter]
    fn noise_var(&self, py: Python<'_>) -> PyResult<Out> {
        let s = self.inner.sensors();
        array(py, &[s.len()], s.iter().map(|s| s.noise_var).collect())
    }

    /// Where the agents are now, (agents, 3).
    #[getter]
    fn agents(&self, py: Python<'_>) -> PyResult<Out> {
        let a = self.inner.agents();
        array(
            py,
            &[a.len(), 3],
            a.iter().flat_map(|x| [x.x, x.y, x.z]).collect(),
        )
    }

    /// Agent `agent` measures every sensor: the RSS (dB), (n,), drawn from the world's noise
    /// stream.
    fn measure(&mut self, py: Python<'_>, agent: usize) -> PyResult<Out> {
        let agents = self.inner.agents().len();
        if agent >= agents {
            return Err(invalid(format!(
                "agent {agent} is out of range: the world has {agents} agents"
            )));
        }
        let y = self.inner.measure(agent);
        array(py, &[y.len()], y)
    }

    /// Move every agent by its move index (0..24), as a planner's first moves do.
    fn apply(&mut self, moves: Vec<usize>) -> PyResult<()> {
        if let Some(m) = moves.iter().find(|&&m| m >= plan::N_MOVES) {
            return Err(invalid(format!(
                "moves: a move index must be in 0..{}, got {m}",
                plan::N_MOVES
            )));
        }
        self.inner.apply(&moves).map_err(|e| invalid(e.to_string()))
    }

    fn __repr__(&self) -> String {
        format!(
            "World(sensors={}, agents={})",
            self.inner.sensors().len(),
            self.inner.agents().len()
        )
    }
}

/// The mean RSS (dB) of every sensor at every position, (m, n): K − 10 γ log10 ‖x − s‖.
#[pyfunction]
fn mean_rss(py: Python<'_>, params: Array<'_>, positions: Array<'_>) -> PyResult<Out> {
    let p = params_of(&params, "params")?;
    let x = positions_of(&positions, "positions")?;
    let out: Vec<f64> = x
        .iter()
        .flat_map(|x| p.iter().map(move |p| p.mean_rss(x)))
        .collect();
    array(py, &[x.len(), p.len()], out)
}

/// The Fisher information of one measurement from each of `positions`, per sensor at `params`,
/// plus `prior` (a 5×5 block added to every sensor's) where given: (n, 5, 5).
#[pyfunction]
#[pyo3(signature = (params, noise_var, positions, prior = None))]
fn fisher_information(
    py: Python<'_>,
    params: Array<'_>,
    noise_var: Array<'_>,
    positions: Array<'_>,
    prior: Option<Array<'_>>,
) -> PyResult<Out> {
    let p = params_of(&params, "params")?;
    let v = noise_of(&noise_var, p.len())?;
    let x = positions_of(&positions, "positions")?;
    let prior = prior
        .map(|b| {
            values(&b, "prior", &[Is(PARAMS), Is(PARAMS)], "a 5×5 block")
                .map(|v| Block::from_row_slice(&v))
        })
        .transpose()?;
    let blocks = py
        .detach(|| fisher::accumulated_information(prior, &Positions::from(x.as_slice()), &p, &v));
    array(py, &[blocks.len(), PARAMS, PARAMS], block_values(&blocks))
}

/// The planner's cost of the information of every sensor, (n, 5, 5): Σ_j tr F_j⁻¹
/// (`a_optimal`, the paper's), −Σ_j log det F_j (`d_optimal`) or Σ_j λ_max(F_j⁻¹)
/// (`e_optimal`); +∞ where a block is singular.
#[pyfunction]
#[pyo3(signature = (information, criterion = "a_optimal"))]
fn cost(information: Array<'_>, criterion: &str) -> PyResult<f64> {
    let c = criterion_of(criterion)?;
    let blocks = blocks_of(&information, "information", None)?;
    Ok(fisher::cost(&blocks, c))
}

/// The Cramér–Rao standard deviations √diag(F⁻¹) of every sensor, (n, 5) (+∞ where F is
/// singular).
#[pyfunction]
fn crlb_sd(py: Python<'_>, information: Array<'_>) -> PyResult<Out> {
    let blocks = blocks_of(&information, "information", None)?;
    let sd: Vec<f64> = blocks.iter().flat_map(fisher::crlb_sd).collect();
    array(py, &[blocks.len(), PARAMS], sd)
}

// ---------------------------------------------------------------------------------------------
// The estimator

/// The estimate after one step: parameters, information at them (prior included), and the
/// cost tr F⁻¹ summed over the sensors.
#[pyclass(name = "Estimate", module = "fimrh", frozen, get_all)]
#[derive(Debug)]
struct PyEstimate {
    /// θ̂ of every sensor, (n, 5).
    params: Out,
    /// The accumulated information at θ̂, (n, 5, 5).
    information: Out,
    /// √diag(F⁻¹) of every sensor, (n, 5).
    sd: Out,
    /// Σ_j tr F_j⁻¹ at θ̂.
    cost: f64,
    /// Sensors whose fit stopped at the iteration cap before its convergence test passed.
    capped: usize,
}

#[pymethods]
impl PyEstimate {
    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "Estimate(sensors={}, cost={}, capped={})",
            self.params.bind(py).shape()[0],
            self.cost,
            self.capped
        )
    }
}

fn estimate_of(py: Python<'_>, e: closed_loop::StepEstimate) -> PyResult<PyEstimate> {
    let n = e.params.len();
    Ok(PyEstimate {
        params: array(
            py,
            &[n, PARAMS],
            e.params.iter().flat_map(params_row).collect(),
        )?,
        sd: array(
            py,
            &[n, PARAMS],
            e.information.iter().flat_map(fisher::crlb_sd).collect(),
        )?,
        information: array(py, &[n, PARAMS, PARAMS], block_values(&e.information))?,
        cost: e.cost,
        capped: e.capped,
    })
}

/// The closed loop's estimator, fed one step at a time: every measurement so far, re-fitted
/// after each step by maximum likelihood (the config's `[estimator]`), as `fimrh estimate` and
/// `fimrh sim` do.
#[pyclass(name = "Estimator", module = "fimrh")]
#[derive(Debug)]
struct PyEstimator {
    role: EstimatorRole,
    sensors: usize,
    steps: usize,
}

#[pymethods]
impl PyEstimator {
    #[new]
    fn new(config: &PyConfig, noise_var: Array<'_>) -> PyResult<Self> {
        let n = config.inner.world.sensors;
        let v = noise_of(&noise_var, n)?;
        Ok(Self {
            role: EstimatorRole::new(&config.inner, v),
            sensors: n,
            steps: 0,
        })
    }

    /// Take one step's measurements, `positions` (a, 3) and `rss` (a, n) in agent order, and
    /// re-estimate.
    fn step(
        &mut self,
        py: Python<'_>,
        positions: Array<'_>,
        rss: Array<'_>,
    ) -> PyResult<PyEstimate> {
        let x = positions_of(&positions, "positions")?;
        let y = values(
            &rss,
            "rss",
            &[Is(x.len()), Is(self.sensors)],
            "one row of every sensor's RSS (dB) per position",
        )?;
        let n = self.sensors;
        let role = &mut self.role;
        let e = py.detach(|| role.step(x.iter().zip(y.chunks_exact(n)).map(|(&x, y)| (x, y))));
        self.steps += 1;
        estimate_of(py, e)
    }

    /// Steps taken in so far.
    #[getter]
    fn steps(&self) -> usize {
        self.steps
    }

    fn __repr__(&self) -> String {
        format!("Estimator(sensors={}, steps={})", self.sensors, self.steps)
    }
}

// ---------------------------------------------------------------------------------------------
// The planners

/// One planning step's answer.
#[pyclass(name = "Plan", module = "fimrh", frozen, get_all)]
#[derive(Debug)]
struct PyPlan {
    /// The planned move indices (0..24), one per planned step.
    moves: Vec<usize>,
    /// The planned displacements (m), (T, 3).
    displacements: Out,
    /// J of the plan under the planner's cost.
    cost: f64,
    /// For an exact search its deadline stopped: the certified gap (the optimum is at most this
    /// much lower); `None` when the search finished.
    gap: Option<f64>,
    /// Leaves whose cost was evaluated.
    leaves: u64,
    /// Leaves skipped inside subtrees branch and bound pruned.
    leaves_skipped: u64,
    /// Subtrees branch and bound pruned.
    subtrees_pruned: u64,
}

#[pymethods]
impl PyPlan {
    fn __repr__(&self) -> String {
        format!("Plan(moves={:?}, cost={})", self.moves, self.cost)
    }
}

fn plan_of(py: Python<'_>, problem: &PlanProblem, p: plan::Plan) -> PyResult<PyPlan> {
    if !p.cost.is_finite() {
        return Err(PlanFailed::new_err(format!(
            "the problem's numbers give a cost of {} (too large or too small information for \
             f64)",
            p.cost
        )));
    }
    let d: Vec<f64> = p
        .moves
        .iter()
        .flat_map(|&m| {
            let d = problem.moves.delta(m);
            [d.x, d.y, d.z]
        })
        .collect();
    Ok(PyPlan {
        displacements: array(py, &[p.moves.len(), 3], d)?,
        moves: p.moves,
        cost: p.cost,
        gap: p.gap,
        leaves: p.stats.leaves,
        leaves_skipped: p.stats.leaves_skipped,
        subtrees_pruned: p.stats.subtrees_pruned,
    })
}

fn solve(
    py: Python<'_>,
    problem: &PlanProblem,
    seed: u64,
    threads: Option<usize>,
) -> PyResult<PyPlan> {
    let p = py
        .detach(|| {
            on_threads(threads, || {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                plan::plan(problem, &mut rng)
            })
        })?
        .map_err(|e| PlanFailed::new_err(e.to_string()))?;
    plan_of(py, problem, p)
}

/// One planning step of the config's planner (`[planner]`, `[moves]`, `[envelope]`) for an
/// agent at `position` after `step` steps, planning on `params` (n, 5) with noise variances
/// `noise_var` (n,) and accumulated information `information` (n, 5, 5, prior included): the
/// estimate, the truth, or any parameters the caller chooses. `method` overrides the config's;
/// `seed` drives `random`; `threads` sizes the search's pool (default: one per core).
#[pyfunction]
#[pyo3(signature = (config, position, params, noise_var, information, *, step = 0, method = None, seed = 0, threads = None))]
#[pyo3(name = "plan")]
#[allow(clippy::too_many_arguments)]
fn plan_step(
    py: Python<'_>,
    config: &PyConfig,
    position: Array<'_>,
    params: Array<'_>,
    noise_var: Array<'_>,
    information: Array<'_>,
    step: usize,
    method: Option<&str>,
    seed: u64,
    threads: Option<usize>,
) -> PyResult<PyPlan> {
    let c = &config.inner;
    let method = method_or(method, c)?;
    let x = values(&position, "position", &[Is(3)], "x, y, z")?;
    let x = problem_file::agent_position(&[x[0], x[1], x[2]]).map_err(invalid)?;
    let p = params_of(&params, "params")?;
    problem_file::check_sizes(p.len(), step).map_err(invalid)?;
    let v = values(
        &noise_var,
        "noise_var",
        &[Is(p.len())],
        "one variance (dB²) per sensor",
    )?;
    let f = blocks_of(&information, "information", Some(p.len()))?;
    let mut nodes = Vec::with_capacity(p.len());
    for (j, ((p, &v), f)) in p.iter().zip(&v).zip(&f).enumerate() {
        let rows: Vec<Vec<f64>> = (0..PARAMS)
            .map(|i| f.row(i).iter().copied().collect())
            .collect();
        nodes.push(
            problem_file::node(j, p.gamma, p.k, &p.position.into(), v, &rows).map_err(invalid)?,
        );
    }
    let problem = PlanProblem {
        nodes,
        ..settings::plan_problem(c, method, step, x, &[], &[], &[])
    };
    if method == Method::DpS {
        config::check_penalty(step, problem.settings.horizon, problem.settings.beta)
            .map_err(|m| invalid(format!("planner.beta: {m}")))?;
    }
    if let Some(why) = problem.envelope.violation(&x) {
        return Err(invalid(format!("position is outside the envelope: {why}")));
    }
    solve(py, &problem, seed, threads)
}

/// One planning step from a problem file's JSON text (the format of `fimrh plan --problem`,
/// docs/usage.md), validated and solved as `fimrh plan` does.
#[pyfunction]
#[pyo3(signature = (text, *, threads = None))]
fn plan_problem(py: Python<'_>, text: &str, threads: Option<usize>) -> PyResult<PyPlan> {
    let (problem, seed) =
        problem_file::parse(text).map_err(|e| invalid(format!("invalid problem: {e}")))?;
    solve(py, &problem, seed, threads)
}

// ---------------------------------------------------------------------------------------------
// The closed loop

/// Everything one simulated realization produced (what `fimrh sim` writes).
#[pyclass(name = "Simulation", module = "fimrh", frozen, get_all)]
#[derive(Debug)]
struct PySimulation {
    /// The planner method.
    method: String,
    /// True parameters, (n, 5).
    truth: Out,
    /// Noise variances (dB²), (n,).
    noise_var: Out,
    /// Measurement positions, (steps, agents, 3).
    positions: Out,
    /// RSS of every measurement (dB), (steps, agents, n).
    rss: Out,
    /// The estimate after each step, (steps, n, 5).
    estimates: Out,
    /// tr F⁻¹ at the estimate after each step, (steps,).
    costs: Out,
    /// Seconds planning at each step but the last, (steps − 1,).
    plan_seconds: Out,
    /// Seconds estimating at each step, (steps,).
    estimate_seconds: Out,
    /// Fits stopped at the iteration cap, per step.
    capped: Vec<usize>,
    /// tr F⁻¹ of the final information (prior where the config has one) at the truth.
    trace_crlb_at_truth: f64,
    /// The same at the final estimate.
    trace_crlb_at_estimate: f64,
    /// tr F⁻¹ at the truth of the measurements alone (no prior).
    trace_crlb_at_truth_without_prior: f64,
    /// Per sensor, of the final estimate: ‖ŝ − s‖ (m), |γ̂ − γ|, |K̂ − K| (dB); (n, 3).
    errors: Out,
    /// Leaves evaluated over the run.
    leaves: u64,
    /// Leaves skipped in pruned subtrees over the run.
    leaves_skipped: u64,
    /// The plans of every planning step (all steps but the last): per step, (agents, T + 1, 3),
    /// the positions each agent's plan flies through from where it measured (T is the step's
    /// horizon: 1 for greedy and random, shorter near the end of a mission).
    plans: Vec<Out>,
}

/// The planned positions of one planning step: (moves per agent, positions of every agent from
/// its start, flattened).
fn planned_path(s: &closed_loop::PlannedStep<'_>) -> (usize, Vec<f64>) {
    let len = s.plans.iter().map(|p| p.moves.len()).max().unwrap_or(0);
    let mut out = Vec::with_capacity(s.plans.len() * (len + 1) * 3);
    for (problem, plan) in s.problems.iter().zip(s.plans) {
        let mut x = problem.position;
        out.extend([x.x, x.y, x.z]);
        for i in 0..len {
            // A shorter plan (a joint plan's agents all have `len`) stays where it ended.
            if let Some(&m) = plan.moves.get(i) {
                x += problem.moves.delta(m);
            }
            out.extend([x.x, x.y, x.z]);
        }
    }
    (len, out)
}

#[pymethods]
impl PySimulation {
    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "Simulation(method={:?}, steps={}, trace_crlb_at_truth={})",
            self.method,
            self.costs.bind(py).shape()[0],
            self.trace_crlb_at_truth
        )
    }
}

/// Run realization `realization` of `config` in process, as `fimrh sim` does (`method`
/// overrides the config's); `threads` sizes the planner's pool.
#[pyfunction]
#[pyo3(signature = (config, *, realization = 0, method = None, threads = None))]
fn simulate(
    py: Python<'_>,
    config: &PyConfig,
    realization: usize,
    method: Option<&str>,
    threads: Option<usize>,
) -> PyResult<PySimulation> {
    let c = &config.inner;
    let method = method_or(method, c)?;
    let c = if method == c.planner.method {
        c.clone()
    } else {
        let mut c = c.clone();
        c.planner.method = method;
        c.validate()
            .map_err(|e| invalid(format!("invalid config: {e}")))?;
        c
    };
    check_realization(&c, realization)?;
    if method == Method::DpS {
        c.check_penalty()
            .map_err(|e| invalid(format!("invalid config: {e}")))?;
    }
    // Every planning step's plans, as the positions each agent would fly through.
    let mut planned: Vec<(usize, Vec<f64>)> = Vec::with_capacity(c.steps);
    let r = py
        .detach(|| {
            on_threads(threads, || {
                closed_loop::simulate_observed(&c, method, realization, |s| {
                    planned.push(planned_path(s));
                    Ok::<(), plan::PlanError>(())
                })
            })
        })?
        .map_err(|e| PlanFailed::new_err(format!("cannot plan: {e}")))?;
    let steps = r.estimates.len();
    let agents = c.agents.len();
    let n = r.truth.len();
    let plans = planned
        .into_iter()
        .map(|(len, path)| array(py, &[agents, len + 1, 3], path))
        .collect::<PyResult<_>>()?;
    Ok(PySimulation {
        plans,
        method: r.method.name().to_string(),
        truth: array(
            py,
            &[n, PARAMS],
            r.truth.iter().flat_map(|s| params_row(&s.params)).collect(),
        )?,
        noise_var: array(py, &[n], r.truth.iter().map(|s| s.noise_var).collect())?,
        positions: array(
            py,
            &[steps, agents, 3],
            r.trajectory
                .iter()
                .flat_map(|t| [t.position.x, t.position.y, t.position.z])
                .collect(),
        )?,
        rss: array(py, &[steps, agents, n], r.rss.clone())?,
        estimates: array(
            py,
            &[steps, n, PARAMS],
            r.estimates.iter().flatten().flat_map(params_row).collect(),
        )?,
        costs: array(py, &[r.costs.len()], r.costs.clone())?,
        plan_seconds: array(py, &[r.plan_seconds.len()], r.plan_seconds.clone())?,
        estimate_seconds: array(py, &[r.estimate_seconds.len()], r.estimate_seconds.clone())?,
        capped: r.capped.clone(),
        trace_crlb_at_truth: r.trace_crlb_at_truth,
        trace_crlb_at_estimate: r.trace_crlb_at_estimate,
        trace_crlb_at_truth_without_prior: r.trace_crlb_at_truth_without_prior(),
        errors: array(
            py,
            &[n, 3],
            r.errors().iter().flat_map(|&(a, b, c)| [a, b, c]).collect(),
        )?,
        leaves: r.search.leaves,
        leaves_skipped: r.search.leaves_skipped,
    })
}

/// fimrh's numerical core, in process.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("N_MOVES", plan::N_MOVES)?;
    m.add("MAX_HORIZON", plan::MAX_HORIZON)?;
    m.add(
        "METHODS",
        Method::ALL.iter().map(|m| m.name()).collect::<Vec<_>>(),
    )?;
    m.add("InvalidInput", py.get_type::<InvalidInput>())?;
    m.add("PlanFailed", py.get_type::<PlanFailed>())?;
    m.add_class::<PyConfig>()?;
    m.add_class::<PyWorld>()?;
    m.add_class::<PyEstimate>()?;
    m.add_class::<PyEstimator>()?;
    m.add_class::<PyPlan>()?;
    m.add_class::<PySimulation>()?;
    m.add_function(wrap_pyfunction!(mean_rss, m)?)?;
    m.add_function(wrap_pyfunction!(fisher_information, m)?)?;
    m.add_function(wrap_pyfunction!(cost, m)?)?;
    m.add_function(wrap_pyfunction!(crlb_sd, m)?)?;
    m.add_function(wrap_pyfunction!(plan_step, m)?)?;
    m.add_function(wrap_pyfunction!(plan_problem, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    Ok(())
}
