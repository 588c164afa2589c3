//! CADRL's network input for the trainer (`training/cadrl.py`): the joint states
//! `crowdsim::cadrl` builds for the server, as numpy arrays, so that training and serving read one
//! implementation. Robots and humans come in `raw_state()`'s layout.

use numpy::{
    AllowTypeChange, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2, PyArrayMethods, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crowdsim::Vec2;
use crowdsim::cadrl::{self, Human, JOINT_STATE_DIM, Robot};

/// `robot` float64 `[8]` (px, py, vx, vy, radius, gx, gy, v_pref) as CADRL's robot.
fn robot_of(robot: &PyArrayLike1<'_, f64, AllowTypeChange>) -> PyResult<Robot> {
    let r = robot.as_array();
    if r.len() != 8 {
        return Err(PyValueError::new_err(format!("robot must have shape (8,), got {:?}", robot.shape())));
    }
    Ok(Robot {
        position: Vec2::new(r[0], r[1]),
        velocity: Vec2::new(r[2], r[3]),
        radius: r[4],
        goal: Vec2::new(r[5], r[6]),
        v_pref: r[7],
    })
}

/// `humans` float64 `[N, 5]` (px, py, vx, vy, radius) as CADRL's humans.
fn humans_of(humans: &PyArrayLike2<'_, f64, AllowTypeChange>) -> PyResult<Vec<Human>> {
    if humans.shape()[1] != 5 {
        return Err(PyValueError::new_err(format!(
            "humans must have shape (N, 5), got {:?}",
            humans.shape()
        )));
    }
    Ok(humans
        .as_array()
        .rows()
        .into_iter()
        .map(|h| Human { position: Vec2::new(h[0], h[1]), velocity: Vec2::new(h[2], h[3]), radius: h[4] })
        .collect())
}

/// Rows of `JOINT_STATE_DIM` float32 numbers as a `[rows, JOINT_STATE_DIM]` array.
fn rows_array<'py>(py: Python<'py>, flat: Vec<f32>) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let rows = flat.len() / JOINT_STATE_DIM;
    PyArray1::from_vec(py, flat).reshape([rows, JOINT_STATE_DIM])
}

/// CADRL's joint state (`crowdsim::cadrl::joint_state`, layout `CADRL_JOINT_STATE_SPEC`) of `robot`
/// (float64 `[8]`: px, py, vx, vy, radius, gx, gy, v_pref) with each human of `humans` (float64
/// `[N, 5]`: px, py, vx, vy, radius): float32 `[N, 13]`, row `i` for human `i`.
#[pyfunction]
fn cadrl_joint_states<'py>(
    py: Python<'py>,
    robot: PyArrayLike1<'py, f64, AllowTypeChange>,
    humans: PyArrayLike2<'py, f64, AllowTypeChange>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let robot = robot_of(&robot)?;
    let flat = humans_of(&humans)?.iter().flat_map(|h| cadrl::joint_state(&robot, h)).collect();
    rows_array(py, flat)
}

/// The input of one lookahead decision (`crowdsim::cadrl::lookahead_rows`): for every world velocity
/// `a` of `actions` (float64 `[A, 2]`) and every human `i`, the joint state after one step of `dt`
/// seconds, the robot moved at `a` (its velocity then `a`) and the humans at constant velocity:
/// float32 `[A * N, 13]`, row `a * N + i`. `robot` and `humans` as in `cadrl_joint_states`.
#[pyfunction]
fn cadrl_lookahead_rows<'py>(
    py: Python<'py>,
    robot: PyArrayLike1<'py, f64, AllowTypeChange>,
    humans: PyArrayLike2<'py, f64, AllowTypeChange>,
    actions: PyArrayLike2<'py, f64, AllowTypeChange>,
    dt: f64,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    if actions.shape()[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "actions must have shape (A, 2), got {:?}",
            actions.shape()
        )));
    }
    let actions: Vec<Vec2> = actions.as_array().rows().into_iter().map(|a| Vec2::new(a[0], a[1])).collect();
    let mut flat = Vec::new();
    cadrl::lookahead_rows(&robot_of(&robot)?, &humans_of(&humans)?, &actions, dt, &mut flat);
    rows_array(py, flat)
}

/// Adds the CADRL functions and constants to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(cadrl_joint_states, m)?)?;
    m.add_function(wrap_pyfunction!(cadrl_lookahead_rows, m)?)?;
    m.add("CADRL_JOINT_STATE_SPEC", cadrl::JOINT_STATE_SPEC)?;
    m.add("CADRL_JOINT_STATE_DIM", JOINT_STATE_DIM)?;
    Ok(())
}
