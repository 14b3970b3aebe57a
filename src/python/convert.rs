//! Conversion of Python values to the core's: arrays (validated, naming the argument), the
//! wall and flow dicts, the obstacle-solver keywords.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::errors::*;
use crate::constraint::{ConstraintRings, ObstacleOptions, ObstacleSolver};
use crate::flow::FlowField;
use crate::rpy;
use crate::wall::Wall;

/// Reads any array-like as float64 with the given trailing shape (`None` = any length), copying
/// into a flat vector. Wrong dtypes and shapes become `ValueError`s that name the argument.
pub(super) fn read_array(
    obj: &Bound<'_, PyAny>,
    name: &str,
    shape: &[Option<usize>],
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj,))
        .map_err(|e| invalid(name, format!("cannot be read as an array ({e})")))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "f" | "i" | "u") {
        return Err(invalid(
            name,
            format!(
                "must be a real numeric array (float64), got dtype {}",
                arr.getattr("dtype")?.str()?
            ),
        ));
    }
    let arr = np.call_method1("ascontiguousarray", (arr, "float64"))?;
    let dims: Vec<usize> = arr.getattr("shape")?.extract()?;
    let ok = dims.len() == shape.len()
        && dims
            .iter()
            .zip(shape)
            .all(|(d, s)| s.is_none_or(|s| s == *d));
    if !ok {
        let want: Vec<String> = shape
            .iter()
            .map(|s| s.map_or("N".to_string(), |v| v.to_string()))
            .collect();
        return Err(invalid(
            name,
            format!("expected shape ({}), got {:?}", want.join(", "), dims),
        ));
    }
    let flat: PyReadonlyArray1<f64> = arr.call_method1("reshape", (-1,))?.extract()?;
    let data = flat
        .as_slice()
        .map_err(|e| invalid(name, e.to_string()))?
        .to_vec();
    Ok((data, dims))
}

pub(super) fn to_n3<'py>(py: Python<'py>, v: Vec<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = v.len() / 3;
    PyArray1::from_vec(py, v).reshape([n, 3])
}

pub(super) fn to_square<'py>(
    py: Python<'py>,
    v: Vec<f64>,
    m: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_vec(py, v).reshape([m, m])
}

pub(super) fn read_beads(
    positions: &Bound<'_, PyAny>,
    radii: &Bound<'_, PyAny>,
    pname: &str,
    rname: &str,
) -> PyResult<(Vec<f64>, Vec<f64>)> {
    let (p, _) = read_array(positions, pname, &[None, Some(3)])?;
    let (r, _) = read_array(radii, rname, &[None])?;
    rpy::check_beads(pname, &p, rname, &r)?;
    Ok((p, r))
}

/// A wall from its dict `{"point": [3], "normal": [3]}`; errors name `wall.<key>`.
pub(super) fn read_wall(obj: &Bound<'_, PyAny>) -> PyResult<Wall> {
    let dict = obj.cast::<PyDict>().map_err(|_| {
        invalid(
            "wall",
            format!(
                "must be None or a dict with keys 'point' and 'normal', got {}",
                obj.get_type().name().map_or("?".into(), |n| n.to_string())
            ),
        )
    })?;
    for key in dict.keys() {
        let key: String = key.str()?.extract()?;
        if key != "point" && key != "normal" {
            return Err(invalid(
                format!("wall.{key}"),
                "unknown key; allowed: point, normal",
            ));
        }
    }
    let vector = |key: &str| -> PyResult<[f64; 3]> {
        let name = format!("wall.{key}");
        let item = dict
            .get_item(key)?
            .ok_or_else(|| invalid(name.as_str(), "is required (a 3-vector)"))?;
        let (v, _) = read_array(&item, &name, &[Some(3)])?;
        Ok([v[0], v[1], v[2]])
    };
    Ok(Wall::new(vector("point")?, vector("normal")?)?)
}

/// The flow kinds the core reads, in the order of [`flow_keys`]'s table.
pub(super) const FLOW_KINDS: [&str; 4] = ["uniform", "linear", "poiseuille", "given"];

/// The keys of each flow kind's dict (besides `kind`): the one definition of the core's flow
/// dicts (`fiberrs._core.flow_kinds()`, from which `fiberrs.flow` builds them).
pub(super) fn flow_keys(kind: &str) -> Option<&'static [&'static str]> {
    Some(match kind {
        "uniform" => &["velocity"],
        "linear" => &["velocity", "gradient", "origin"],
        "poiseuille" => &[
            "max_velocity",
            "direction",
            "across",
            "center",
            "half_width",
        ],
        "given" => &["obstacle_velocity"],
        _ => return None,
    })
}

/// An ambient flow from its dict (`fiberrs.flow.Flow.core()`): `kind` and that kind's keys,
/// each validated; errors name `flow.<key>`.
pub(super) fn read_flow(obj: &Bound<'_, PyAny>) -> PyResult<FlowField> {
    let dict = obj.cast::<PyDict>().map_err(|_| {
        invalid(
            "flow",
            format!(
                "must be None or a dict with a 'kind' key, got {}",
                obj.get_type().name().map_or("?".into(), |n| n.to_string())
            ),
        )
    })?;
    let kind: String = match dict.get_item("kind")? {
        None => return Err(invalid("flow.kind", "is required")),
        Some(k) => k.extract().map_err(|_| {
            invalid(
                "flow.kind",
                format!("must be a string: one of {}", FLOW_KINDS.join(", ")),
            )
        })?,
    };
    let Some(keys) = flow_keys(&kind) else {
        return Err(invalid(
            "flow.kind",
            format!("must be one of {}, got {kind:?}", FLOW_KINDS.join(", ")),
        ));
    };
    for key in dict.keys() {
        let key: String = key.str()?.extract()?;
        if key != "kind" && !keys.contains(&key.as_str()) {
            return Err(invalid(
                format!("flow.{key}"),
                format!(
                    "unknown key for a {kind} flow; allowed: kind, {}",
                    keys.join(", ")
                ),
            ));
        }
    }
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        dict.get_item(key)?.ok_or_else(|| {
            invalid(
                format!("flow.{key}"),
                format!("is required for a {kind} flow"),
            )
        })
    };
    let vector = |key: &str| -> PyResult<Vec<f64>> {
        Ok(read_array(&get(key)?, &format!("flow.{key}"), &[Some(3)])?.0)
    };
    let scalar = |key: &str| -> PyResult<f64> {
        get(key)?
            .extract::<f64>()
            .map_err(|_| invalid(format!("flow.{key}"), "must be a real number"))
    };
    Ok(match kind.as_str() {
        "uniform" => FlowField::uniform(&vector("velocity")?)?,
        "linear" => {
            let (g, _) = read_array(&get("gradient")?, "flow.gradient", &[Some(3), Some(3)])?;
            FlowField::linear(&vector("velocity")?, &g, &vector("origin")?)?
        }
        "poiseuille" => FlowField::poiseuille(
            scalar("max_velocity")?,
            &vector("direction")?,
            &vector("across")?,
            scalar("center")?,
            scalar("half_width")?,
        )?,
        _ => {
            let (v, _) = read_array(
                &get("obstacle_velocity")?,
                "flow.obstacle_velocity",
                &[None, Some(3)],
            )?;
            FlowField::given(v)?
        }
    })
}

/// The Python name of a solver (`"auto" | "dense" | "iterative"`).
pub(super) const fn obstacle_solver_name(s: ObstacleSolver) -> &'static str {
    match s {
        ObstacleSolver::Auto => "auto",
        ObstacleSolver::Dense => "dense",
        ObstacleSolver::Iterative => "iterative",
    }
}

/// Non-negative integers from Python (naming `name` and the entry on a negative one).
pub(super) fn indices(name: &str, v: Option<Vec<i64>>, minimum: i64) -> PyResult<Vec<usize>> {
    let v = v.unwrap_or_default();
    if let Some(k) = v.iter().position(|&x| x < minimum) {
        return Err(invalid(
            name,
            format!("entry {k} must be >= {minimum}, got {}", v[k]),
        ));
    }
    Ok(v.into_iter().map(|x| x as usize).collect())
}

/// The obstacle-solver keywords of `System` as [`ObstacleOptions`] (defaults from
/// [`ObstacleOptions::default`]; the core checks the ranges it owns).
pub(super) fn obstacle_options(
    solver: &str,
    constraint_rings: Option<&Bound<'_, PyAny>>,
    rings: Option<Vec<i64>>,
    ring_obstacle: Option<Vec<i64>>,
    dense_memory_limit: Option<f64>,
    tolerance: f64,
    max_iterations: i64,
) -> PyResult<ObstacleOptions> {
    let d = ObstacleOptions::default();
    let solver = [
        ObstacleSolver::Auto,
        ObstacleSolver::Dense,
        ObstacleSolver::Iterative,
    ]
    .into_iter()
    .find(|&s| obstacle_solver_name(s) == solver)
    .ok_or_else(|| {
        invalid(
            "obstacle_solver",
            format!("must be \"auto\", \"dense\" or \"iterative\", got {solver:?}"),
        )
    })?;
    let rule = "must be \"auto\", \"all\" or an integer K >= 1";
    let constraint_rings = match constraint_rings.filter(|c| !c.is_none()) {
        None => d.constraint_rings,
        Some(c) => {
            if let Ok(name) = c.extract::<String>() {
                match name.as_str() {
                    "auto" => ConstraintRings::Auto,
                    "all" => ConstraintRings::All,
                    _ => return Err(invalid("constraint_rings", format!("{rule}, got {name:?}"))),
                }
            } else if c.is_instance_of::<pyo3::types::PyBool>() {
                return Err(invalid("constraint_rings", format!("{rule}, got {c}")));
            } else if let Ok(k) = c.extract::<i64>() {
                if k < 1 {
                    return Err(invalid("constraint_rings", format!("{rule}, got {k}")));
                }
                ConstraintRings::Central(k as usize)
            } else {
                return Err(invalid("constraint_rings", format!("{rule}, got {c}")));
            }
        }
    };
    let dense_memory_limit = match dense_memory_limit {
        None => d.dense_memory_limit,
        Some(g) if g.is_finite() && g > 0.0 && g * 1073741824.0 < u64::MAX as f64 => {
            ((g * 1073741824.0) as u64).max(1)
        }
        Some(g) => {
            return Err(invalid(
                "dense_memory_limit",
                format!("must be finite and > 0 (GiB), got {g}"),
            ))
        }
    };
    if max_iterations < 1 {
        return Err(invalid(
            "solver_max_iterations",
            format!("must be >= 1, got {max_iterations}"),
        ));
    }
    Ok(ObstacleOptions {
        solver,
        constraint_rings,
        rings: indices("obstacle_rings", rings, 1)?,
        ring_obstacle: indices("obstacle_ring_obstacle", ring_obstacle, 0)?,
        dense_memory_limit,
        tolerance,
        max_iterations: max_iterations as usize,
    })
}

pub(super) fn float_list(obj: &Bound<'_, PyAny>, name: &str, n: usize) -> PyResult<Vec<f64>> {
    let (v, _) = read_array(obj, name, &[Some(n)])?;
    Ok(v)
}

/// `d["constraint_rings"]` as Python names it: `"auto"`, `"all"` or the integer `K`.
pub(super) fn set_constraint_rings(d: &Bound<'_, PyDict>, c: ConstraintRings) -> PyResult<()> {
    match c {
        ConstraintRings::Auto => d.set_item("constraint_rings", "auto"),
        ConstraintRings::All => d.set_item("constraint_rings", "all"),
        ConstraintRings::Central(k) => d.set_item("constraint_rings", k),
    }
}
