//! What a program model reads and writes (DAKOTA's parameters and results files, as JSON):
//! `params.json` is `{"variables": {"a": 0.25, ...}, "generation": 3, "index": 17}`, or with
//! `--batch` `{"candidates": [...]}` of those; `results.json` is
//! `{"objectives": {"f1": 0.1, ...}, "constraints": {"g1": -0.3}}` (or `{"error": "why"}` for a
//! design the model cannot score), or with `--batch` `{"results": [...]}` in the same order.
//! Values are read by name, and every way a results file can be wrong is a short reason that names
//! it, for that candidate only.

use std::collections::BTreeMap;

use serde_json::Value;

use common::problems::external::{ExternalSpec, scores_from_named};
use common::problems::{Candidate, Evaluation};

/// The most a `results.json` may hold for one candidate, bytes; larger files are refused unread.
pub const MAX_RESULTS_BYTES: u64 = 1 << 20;
/// What a batch's `results.json` may hold besides, per candidate, bytes.
pub const MAX_RESULTS_BYTES_PER_CANDIDATE: u64 = 64 << 10;

/// The limit on a `results.json` for `n` candidates (`batch`: in one file of `{"results": [...]}`).
pub fn results_limit(n: usize, batch: bool) -> u64 {
    if batch { MAX_RESULTS_BYTES + MAX_RESULTS_BYTES_PER_CANDIDATE * n as u64 } else { MAX_RESULTS_BYTES }
}

/// One candidate as JSON, its variables in the spec's order (the shortest text that reads back to
/// the same bits: the model sees exactly the design that is scored).
fn candidate_json(spec: &ExternalSpec, c: &Candidate<'_>) -> String {
    let variables: Vec<String> = spec
        .variables
        .iter()
        .zip(c.x)
        .map(|(v, x)| format!("{}: {}", Value::String(v.name.clone()), number(*x)))
        .collect();
    format!("{{\"variables\": {{{}}}, \"generation\": {}, \"index\": {}}}", variables.join(", "), c.generation, c.index)
}

/// A finite number as JSON (vectors are checked finite before they reach a model).
fn number(x: f64) -> String {
    serde_json::to_string(&x).unwrap_or_else(|_| "null".into())
}

/// `params.json` of one candidate.
pub fn params(spec: &ExternalSpec, c: &Candidate<'_>) -> String {
    candidate_json(spec, c) + "\n"
}

/// `params.json` of a batch.
pub fn batch_params(spec: &ExternalSpec, candidates: &[Candidate<'_>]) -> String {
    let all: Vec<String> = candidates.iter().map(|c| candidate_json(spec, c)).collect();
    format!("{{\"candidates\": [\n{}\n]}}\n", all.join(",\n"))
}

/// The environment of one candidate's run: `SO_VAR_<name>` per variable (Rust's shortest
/// round-trip form, an exponent for very large or small values), `SO_GENERATION`, `SO_INDEX`.
pub fn environment(spec: &ExternalSpec, c: &Candidate<'_>) -> Vec<(String, String)> {
    let mut env: Vec<(String, String)> =
        spec.variables.iter().zip(c.x).map(|(v, x)| (format!("SO_VAR_{}", v.name), format!("{x:?}"))).collect();
    env.push(("SO_GENERATION".into(), c.generation.to_string()));
    env.push(("SO_INDEX".into(), c.index.to_string()));
    env
}

/// Parses a results file's text: JSON, or why not.
fn parse(text: &[u8]) -> Result<Value, String> {
    serde_json::from_slice(text).map_err(|_| {
        let text = String::from_utf8_lossy(text);
        if ["NaN", "Infinity"].iter().any(|t| text.contains(t)) {
            "results.json holds NaN or Infinity: a value is not finite".to_string()
        } else {
            "results.json is not JSON".to_string()
        }
    })
}

/// A table of numbers by name (`objectives` or `constraints`), absent meaning empty.
fn numbers(result: &serde_json::Map<String, Value>, key: &str, what: &str) -> Result<BTreeMap<String, f64>, String> {
    let Some(value) = result.get(key) else { return Ok(BTreeMap::new()) };
    let Value::Object(table) = value else { return Err(format!("results.json: {key} is not an object")) };
    table
        .iter()
        .map(|(name, v)| match v.as_f64() {
            Some(x) => Ok((name.clone(), x)),
            None => Err(format!("results.json: {what} {} is not a number", protocol::printable(name, 40))),
        })
        .collect()
}

/// One candidate's scores from its result object.
fn scores(spec: &ExternalSpec, result: &Value) -> Evaluation {
    let Value::Object(result) = result else { return Err("results.json: a result is not an object".into()) };
    if let Some(error) = result.get("error") {
        let why = error.as_str().map_or_else(|| error.to_string(), str::to_string);
        return Err(format!("the model: {}", protocol::printable(&why, 120)));
    }
    if !result.contains_key("objectives") {
        return Err("results.json: no objectives".into());
    }
    let objectives = numbers(result, "objectives", "objective")?;
    let constraints = numbers(result, "constraints", "constraint")?;
    scores_from_named(spec, &objectives, &constraints).map_err(|e| format!("results.json: {e}"))
}

/// One candidate's scores from its `results.json` text.
pub fn results(spec: &ExternalSpec, text: &[u8]) -> Evaluation {
    scores(spec, &parse(text)?)
}

/// A batch's scores from its `results.json` text, one per candidate: a file that cannot be read
/// as `n` results fails all of them; a bad result fails its own candidate only.
pub fn batch_results(spec: &ExternalSpec, text: &[u8], n: usize) -> Vec<Evaluation> {
    let all = |reason: String| vec![Err(reason); n];
    let value = match parse(text) {
        Ok(v) => v,
        Err(reason) => return all(reason),
    };
    let Some(Value::Array(results)) = value.get("results") else {
        return all("results.json: no \"results\" list".into());
    };
    if results.len() != n {
        return all(format!("results.json: {} results for {n} candidates", results.len()));
    }
    results.iter().map(|r| scores(spec, r)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::problems::Scores;
    use common::problems::external::ExternalVariable;

    fn spec() -> ExternalSpec {
        ExternalSpec {
            name: "m".into(),
            variables: vec![
                ExternalVariable { name: "a".into(), lower: 0.0, upper: 1.0 },
                ExternalVariable { name: "b".into(), lower: -2.0, upper: 2.0 },
            ],
            objectives: vec!["f1".into(), "f2".into()],
            constraints: vec!["g1".into()],
        }
    }

    #[test]
    fn params_carry_the_exact_design_and_where_it_comes_from() {
        let x = [0.1 + 0.2, -1e-300];
        let c = Candidate { generation: 3, index: 17, x: &x };
        let text = params(&spec(), &c);
        assert_eq!(
            text,
            "{\"variables\": {\"a\": 0.30000000000000004, \"b\": -1e-300}, \"generation\": 3, \"index\": 17}\n"
        );
        let back: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(back["variables"]["a"].as_f64().unwrap().to_bits(), x[0].to_bits());
        assert_eq!(back["variables"]["b"].as_f64().unwrap().to_bits(), x[1].to_bits());
        let env = environment(&spec(), &c);
        assert_eq!(env[0], ("SO_VAR_a".to_string(), "0.30000000000000004".to_string()));
        assert_eq!(env[1].1.parse::<f64>().unwrap().to_bits(), x[1].to_bits());
        assert_eq!(&env[2..], [("SO_GENERATION".into(), "3".into()), ("SO_INDEX".into(), "17".into())]);
        let batch: Value = serde_json::from_str(&batch_params(&spec(), &[c, Candidate { index: 18, ..c }])).unwrap();
        assert_eq!(batch["candidates"][1]["index"], 18);
        assert_eq!(batch["candidates"][0]["variables"]["b"].as_f64(), Some(-1e-300));
    }

    #[test]
    fn results_are_read_by_name_and_every_fault_has_its_reason() {
        let s = spec();
        let good = br#"{"objectives": {"f2": 2.5, "f1": 0.1}, "constraints": {"g1": -0.3}}"#;
        assert_eq!(results(&s, good), Ok(Scores { objectives: vec![0.1, 2.5], constraints: vec![-0.3] }));
        let cases: [(&[u8], &str); 10] = [
            (b"not json", "results.json is not JSON"),
            (br#"{"objectives": {"f1": NaN, "f2": 1}}"#, "NaN or Infinity"),
            (br#"{"objectives": {"f1": 1, "f2": 1e999}, "constraints": {"g1": 0}}"#, "not JSON"),
            (br#"{"objectives": {"f1": "x", "f2": 1}, "constraints": {"g1": 0}}"#, "objective f1 is not a number"),
            (br#"{"objectives": [1, 2]}"#, "objectives is not an object"),
            (br#"{"objectives": {"f1": 1}, "constraints": {"g1": 0}}"#, "missing objective \"f2\""),
            (br#"{"objectives": {"f1": 1, "f2": 2}}"#, "missing constraint \"g1\""),
            (br#"{"objectives": {"f1": 1, "f2": 2, "F3": 0}, "constraints": {"g1": 0}}"#, "unknown objective \"F3\""),
            (br#"{"error": "mesh did not converge"}"#, "the model: mesh did not converge"),
            (br#"[]"#, "a result is not an object"),
        ];
        for (text, needle) in cases {
            let err = results(&s, text).unwrap_err();
            assert!(err.contains(needle), "{}: {err}", String::from_utf8_lossy(text));
        }
        assert!(results(&s, br#"{"constraints": {"g1": 0}}"#).unwrap_err().contains("no objectives"));
    }

    #[test]
    fn a_batch_fails_whole_only_when_its_file_does() {
        let s = spec();
        let text = br#"{"results": [{"objectives": {"f1": 1, "f2": 2}, "constraints": {"g1": 0}}, {"error": "no"}]}"#;
        let r = batch_results(&s, text, 2);
        assert!(r[0].is_ok() && r[1].as_ref().unwrap_err().contains("the model: no"));
        let short = batch_results(&s, text, 3);
        assert!(short.iter().all(|e| e.as_ref().unwrap_err() == "results.json: 2 results for 3 candidates"));
        assert!(batch_results(&s, b"{}", 2).iter().all(|e| e.as_ref().unwrap_err().contains("no \"results\" list")));
        assert_eq!(results_limit(1, false), 1 << 20);
        assert_eq!(results_limit(16, true), (1 << 20) + 16 * (64 << 10));
    }
}
