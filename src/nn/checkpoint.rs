//! Checkpoints: every parameter (name, shape, values) and optionally Adam's state, with the
//! model's kind and sizes, as one JSON document.
//!
//! Values are written in the model's own precision: serde_json prints the shortest decimal
//! that parses back to the same float, so an `f32` model round-trips bit for bit (tested).
//! Loading validates the whole file before changing anything: a checkpoint of another model
//! fails with [`NnError::WrongModel`] naming the first differing parameter, a parameter of the
//! wrong shape with [`NnError::Shape`], a non-finite weight or moment (JSON's `1e39` reads as an
//! infinite `f32`) or an invalid optimizer setting with [`NnError::Param`], and an unreadable or
//! malformed file with [`NnError::Io`] / [`NnError::Json`] naming the value's path in the
//! document (`params[3].data[17]`), never a panic.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::autodiff::{Real, Tensor};

use super::adam::Adam;
use super::error::{NnError, Result};
use super::model::{ActorCritic, ModelConfig};

/// The format tag written into every checkpoint.
pub const FORMAT: &str = "mmdegat-checkpoint-1";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry<T> {
    name: String,
    shape: Vec<usize>,
    data: Vec<T>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct AdamState<T> {
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    t: u64,
    m: Vec<Entry<T>>,
    v: Vec<Entry<T>>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct File<T> {
    format: String,
    model: ModelConfig,
    params: Vec<Entry<T>>,
    adam: Option<AdamState<T>>,
}

/// The tensors as entries; JSON has no NaN or infinity, so a non-finite value is an error
/// naming its parameter (rather than a `null` that would only fail on loading).
fn entries<T: Real>(names: &[String], values: &[Tensor<T>], what: &str) -> Result<Vec<Entry<T>>> {
    names
        .iter()
        .zip(values)
        .map(|(n, v)| {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(NnError::Param { name: n.clone(), reason: format!("{what}: non-finite value, not saved") });
            }
            Ok(Entry { name: n.clone(), shape: v.shape().to_vec(), data: v.iter().copied().collect() })
        })
        .collect()
}

/// The checkpoint of `model` (and `adam`, if given) as JSON text.
pub fn to_json<T: Real + Serialize>(model: &ActorCritic<T>, adam: Option<&Adam<T>>) -> Result<String> {
    let names = model.params().names();
    let file = File {
        format: FORMAT.into(),
        model: *model.config(),
        params: entries(names, model.params().values(), "params")?,
        adam: match adam {
            Some(a) => Some(AdamState {
                lr: a.lr,
                beta1: a.beta1,
                beta2: a.beta2,
                eps: a.eps,
                t: a.t,
                m: entries(names, &a.m, "adam.m")?,
                v: entries(names, &a.v, "adam.v")?,
            }),
            None => None,
        },
    };
    serde_json::to_string(&file).map_err(|e| NnError::Json { path: None, message: format!("cannot serialise: {e}") })
}

/// Checks `entries` against the model's parameters and converts them to tensors. Every value
/// must be finite, and with `non_negative` (Adam's second moments) also at least 0: either
/// would turn the first update's weights into NaN.
fn tensors<T: Real>(
    model: &ActorCritic<T>,
    entries: Vec<Entry<T>>,
    what: &str,
    non_negative: bool,
) -> Result<Vec<Tensor<T>>> {
    let store = model.params();
    if entries.len() != store.len() {
        return Err(NnError::Param {
            name: format!("<{what}>"),
            reason: format!("checkpoint has {} tensors, the model {}", entries.len(), store.len()),
        });
    }
    entries
        .into_iter()
        .zip(store.iter())
        .map(|(e, (name, value))| {
            if e.name != name {
                return Err(NnError::Param {
                    name: name.into(),
                    reason: format!("{what}: checkpoint has {:?} in its place", e.name),
                });
            }
            if e.shape != value.shape() || e.data.len() != value.len() {
                let found = if e.shape == value.shape() { vec![e.data.len()] } else { e.shape };
                return Err(NnError::Shape { name: e.name, expected: value.shape().to_vec(), found });
            }
            let bad = e.data.iter().position(|x| !x.is_finite() || (non_negative && *x < T::zero()));
            if let Some(i) = bad {
                let want = if non_negative { "finite and >= 0" } else { "finite" };
                return Err(NnError::Param {
                    name: e.name,
                    reason: format!("{what}: value {i} is {:?}, it must be {want}", e.data[i]),
                });
            }
            Tensor::from_shape_vec(e.shape, e.data)
                .map_err(|err| NnError::Param { name: e.name, reason: err.to_string() })
        })
        .collect()
}

/// The optimizer settings a checkpoint may hold: the ranges `Adam` divides and takes powers by.
fn check_adam_settings<T>(a: &AdamState<T>) -> Result<()> {
    let settings = [
        ("lr", a.lr, a.lr.is_finite() && a.lr >= 0.0, "finite and >= 0"),
        ("beta1", a.beta1, (0.0..1.0).contains(&a.beta1), "in [0, 1)"),
        ("beta2", a.beta2, (0.0..1.0).contains(&a.beta2), "in [0, 1)"),
        ("eps", a.eps, a.eps.is_finite() && a.eps > 0.0, "finite and > 0"),
    ];
    match settings.into_iter().find(|(_, _, ok, _)| !ok) {
        Some((name, value, _, want)) => {
            Err(NnError::Param { name: format!("<adam.{name}>"), reason: format!("is {value}, it must be {want}") })
        }
        None => Ok(()),
    }
}

/// The message of a checkpoint that does not parse: the path of the value to blame (under
/// `at`, where the checkpoint sits in its document) and the parser's message.
fn parse_message(e: serde_path_to_error::Error<serde_json::Error>, at: &str) -> String {
    let path = e.path().to_string();
    let inner = e.into_inner();
    if !inner.is_data() {
        return inner.to_string();
    }
    match (at, path.as_str()) {
        ("", ".") => inner.to_string(),
        ("", p) => format!("{p}: {inner}"),
        (at, ".") => format!("{at}: {inner}"),
        (at, p) => format!("{at}.{p}: {inner}"),
    }
}

/// Loads JSON text written by [`to_json`] into `model` (and `adam`, which then requires the
/// checkpoint to hold optimizer state). Nothing changes unless everything fits.
pub fn from_json<T: Real + DeserializeOwned>(
    text: &str,
    model: &mut ActorCritic<T>,
    adam: Option<&mut Adam<T>>,
) -> Result<()> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let file: File<T> = serde_path_to_error::deserialize(&mut *de)
        .map_err(|e| NnError::Json { path: None, message: parse_message(e, "") })?;
    de.end().map_err(|e| NnError::Json { path: None, message: e.to_string() })?;
    install(file, model, adam)
}

/// [`from_json`] for a checkpoint already parsed as a JSON value, found at `at` in its document
/// (`network` in a training checkpoint): a value of the wrong type is named by its path there.
pub fn from_value<T: Real + DeserializeOwned>(
    value: serde_json::Value,
    at: &str,
    model: &mut ActorCritic<T>,
    adam: Option<&mut Adam<T>>,
) -> Result<()> {
    let file: File<T> = serde_path_to_error::deserialize(value)
        .map_err(|e| NnError::Json { path: None, message: parse_message(e, at) })?;
    install(file, model, adam)
}

/// Checks a parsed checkpoint against `model` (and `adam`) and installs it; nothing changes
/// unless everything fits.
fn install<T: Real>(file: File<T>, model: &mut ActorCritic<T>, adam: Option<&mut Adam<T>>) -> Result<()> {
    if file.format != FORMAT {
        return Err(NnError::Param { name: "<format>".into(), reason: format!("unknown format {:?}", file.format) });
    }
    if file.model != *model.config() {
        let store = model.params();
        let param = store
            .iter()
            .zip(file.params.iter().map(Some).chain(std::iter::repeat(None)))
            .find(|((n, v), e)| e.is_none_or(|e| e.name != *n || e.shape != v.shape()))
            .map(|((n, _), _)| n.to_string())
            .or_else(|| file.params.get(store.len()).map(|e| e.name.clone()))
            .unwrap_or_else(|| "(none: hyper-parameters differ)".into());
        return Err(NnError::WrongModel {
            expected: format!("{:?}", model.config()),
            found: format!("{:?}", file.model),
            param,
        });
    }
    let params = tensors(model, file.params, "params", false)?;
    let state = match (adam.is_some(), file.adam) {
        (true, Some(a)) => {
            check_adam_settings(&a)?;
            let settings = (a.lr, a.beta1, a.beta2, a.eps, a.t);
            Some((tensors(model, a.m, "adam.m", false)?, tensors(model, a.v, "adam.v", true)?, settings))
        }
        (true, None) => {
            return Err(NnError::Param {
                name: "<adam>".into(),
                reason: "the checkpoint has no optimizer state".into(),
            })
        }
        (false, _) => None,
    };
    model.params_mut().values_mut().iter_mut().zip(params).for_each(|(p, v)| *p = v);
    if let (Some(opt), Some((m, v, (lr, beta1, beta2, eps, t)))) = (adam, state) {
        *opt = Adam { lr, beta1, beta2, eps, t, m, v };
    }
    Ok(())
}

/// Writes a checkpoint file.
pub fn save<T: Real + Serialize>(path: &Path, model: &ActorCritic<T>, adam: Option<&Adam<T>>) -> Result<()> {
    let text = to_json(model, adam)?;
    std::fs::write(path, text).map_err(|source| NnError::Io { path: path.display().to_string(), source })
}

/// Reads a checkpoint file into `model` (and `adam`); see [`from_json`].
pub fn load<T: Real + DeserializeOwned>(
    path: &Path,
    model: &mut ActorCritic<T>,
    adam: Option<&mut Adam<T>>,
) -> Result<()> {
    let text =
        std::fs::read_to_string(path).map_err(|source| NnError::Io { path: path.display().to_string(), source })?;
    from_json(&text, model, adam).map_err(|e| match e {
        NnError::Json { message, .. } => NnError::Json { path: Some(path.display().to_string()), message },
        other => other,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::model::ModelKind;
    use rand::{Rng, SeedableRng};

    fn model(kind: ModelKind, seed: u64) -> ActorCritic<f32> {
        ActorCritic::new(ModelConfig::spec(kind), seed).unwrap()
    }

    #[test]
    fn round_trip_is_bit_exact_for_f32_parameters_and_adam_state() {
        let mut a = model(ModelKind::GcnPpo, 1);
        // Awkward f32 values: random bit patterns of every exponent, subnormals, extremes.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for v in a.params_mut().values_mut() {
            v.mapv_inplace(|_| loop {
                let x = f32::from_bits(rng.random::<u32>());
                if x.is_finite() {
                    break x;
                }
            });
        }
        a.params_mut().values_mut()[0].as_slice_mut().unwrap()[..6].copy_from_slice(&[
            f32::MIN_POSITIVE,
            1e-45,
            f32::MAX,
            -0.0,
            0.1,
            16777217.0,
        ]);
        let mut opt = Adam::new(a.params(), 1e-3);
        let grads: Vec<_> = a.params().values().iter().map(|p| p.mapv(|_| rng.random_range(-1.0..1.0))).collect();
        let mut stepped = a.params().clone();
        opt.step(&mut stepped, &grads).unwrap();
        let text = to_json(&a, Some(&opt)).unwrap();

        let mut b = model(ModelKind::GcnPpo, 2);
        let mut opt_b = Adam::new(b.params(), 0.5);
        assert_ne!(b.params(), a.params());
        from_json(&text, &mut b, Some(&mut opt_b)).unwrap();
        let bits = |s: &crate::nn::ParamStore<f32>| -> Vec<u32> {
            s.values().iter().flat_map(|v| v.iter().map(|x| x.to_bits())).collect()
        };
        assert_eq!(bits(b.params()), bits(a.params()));
        assert_eq!(opt_b, opt, "moments, step count and settings");

        a.params_mut().values_mut()[2].as_slice_mut().unwrap()[0] = f32::NAN;
        let err = to_json(&a, None).unwrap_err();
        assert!(err.to_string().contains(&a.params().names()[2]), "{err}");
    }

    #[test]
    fn save_and_load_through_a_file_and_typed_errors_for_bad_files() {
        let dir = std::env::temp_dir().join(format!("mmdegat-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.json");
        let a = model(ModelKind::CnnPpo, 1);
        save(&path, &a, None).unwrap();
        let mut b = model(ModelKind::CnnPpo, 9);
        load(&path, &mut b, None).unwrap();
        assert_eq!(b.params(), a.params());
        let mut opt = Adam::new(b.params(), 0.1);
        assert!(matches!(load(&path, &mut b, Some(&mut opt)), Err(NnError::Param { .. })), "no Adam state saved");

        assert!(matches!(load(&dir.join("missing.json"), &mut b, None), Err(NnError::Io { .. })));
        std::fs::write(&path, "{ not json").unwrap();
        let err = load(&path, &mut b, None).unwrap_err();
        assert!(matches!(err, NnError::Json { .. }) && err.to_string().contains("m.json"), "{err}");
        std::fs::write(&path, r#"{"format":"mmdegat-checkpoint-1","params":[]}"#).unwrap();
        assert!(matches!(load(&path, &mut b, None), Err(NnError::Json { .. })), "missing fields");
        assert_eq!(b.params(), a.params(), "failed loads change nothing");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn wrong_model_and_wrong_shape_fail_naming_the_parameter() {
        let cnn = to_json(&model(ModelKind::CnnPpo, 1), None).unwrap();
        let mut degat = model(ModelKind::DegatPpo, 1);
        let before = degat.params().clone();
        match from_json(&cnn, &mut degat, None) {
            Err(NnError::WrongModel { param, found, .. }) => {
                assert_eq!(param, "degat.l1.w");
                assert!(found.contains("CnnPpo"), "{found}");
            }
            other => panic!("expected WrongModel, got {other:?}"),
        }
        // Same kind, one tensor with a different shape.
        let good = to_json(&model(ModelKind::DegatPpo, 2), None).unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
        let entry = &mut v["params"][3];
        assert_eq!(entry["name"], "degat.l2.w");
        entry["shape"] = serde_json::json!([10, 13]);
        match from_json(&v.to_string(), &mut degat, None) {
            Err(NnError::Shape { name, found, .. }) => assert_eq!((name.as_str(), found), ("degat.l2.w", vec![10, 13])),
            other => panic!("expected Shape, got {other:?}"),
        }
        // Right shape, truncated data.
        let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
        v["params"][1]["data"].as_array_mut().unwrap().pop();
        let err = from_json(&v.to_string(), &mut degat, None).unwrap_err();
        assert!(err.to_string().contains("degat.l1.b"), "{err}");
        assert_eq!(degat.params(), &before);
    }

    #[test]
    fn non_finite_values_and_bad_optimizer_state_fail_naming_the_value_and_change_nothing() {
        let a = model(ModelKind::GcnPpo, 1);
        let opt = Adam::new(a.params(), 1e-3);
        let good: serde_json::Value = serde_json::from_str(&to_json(&a, Some(&opt)).unwrap()).unwrap();
        let name = a.params().names()[0].clone();
        type Breaker = fn(&mut serde_json::Value);
        let cases: [(Breaker, &str); 5] = [
            // 1e39 is past f32's range: serde reads it as infinity.
            (|v| v["params"][0]["data"][2] = serde_json::json!(1e39), "params: value 2 is inf, it must be finite"),
            (|v| v["adam"]["v"][0]["data"][0] = serde_json::json!(-1.0), "adam.v: value 0 is -1.0"),
            (|v| v["adam"]["beta1"] = serde_json::json!(1.0), "<adam.beta1>"),
            (|v| v["params"][0]["data"][0] = serde_json::Value::Null, "at.params[0].data[0]: invalid type: null"),
            (|v| v["adam"]["extra"] = serde_json::json!(0), "at.adam.extra: unknown field `extra`"),
        ];
        let mut b = model(ModelKind::GcnPpo, 2);
        let mut opt_b = Adam::new(b.params(), 0.5);
        let (before, before_opt) = (b.params().clone(), opt_b.clone());
        for (break_it, needle) in cases {
            let mut v = good.clone();
            break_it(&mut v);
            let err = from_value(v, "at", &mut b, Some(&mut opt_b)).unwrap_err().to_string();
            assert!(err.contains(needle), "`{err}` lacks `{needle}`");
            if needle.starts_with("params") {
                assert!(err.contains(&name), "{err}");
            }
            assert_eq!(b.params(), &before);
            assert_eq!(opt_b, before_opt);
        }
        from_value(good, "at", &mut b, Some(&mut opt_b)).unwrap();
        assert_eq!(b.params(), a.params());
    }
}
