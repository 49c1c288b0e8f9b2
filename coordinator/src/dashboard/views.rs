//! What the page is shown of the board: a run as JSON, a front member to simulate, a front as
//! CSV. Read-only views of [`super::board::Board`]; everything in them was checked on the way in.

use serde_json::{Value, json};

use common::problems::ProblemSpec;

use super::board::Board;
use crate::live::messages::FrontPoint;

impl Board {
    /// The page's view of a run (its front only with `with_front`).
    pub fn run_view(&self, id: &str, with_front: bool) -> Option<Value> {
        let r = self.runs.get(id)?;
        let kind = match &r.problem {
            Some(ProblemSpec::Suspension(s)) => Some(s.kind.name()),
            _ => None,
        };
        let limits: Vec<Value> = match &r.problem {
            Some(ProblemSpec::Suspension(s)) => s
                .constraints
                .iter()
                .map(|c| json!({"name": c.name, "metric": c.metric.name(), "limit": c.limit}))
                .collect(),
            _ => Vec::new(),
        };
        let mut view = json!({
            "id": id,
            "phase": r.phase,
            "version": r.version,
            "front_version": r.front_version,
            "first_seen_s": r.first_seen_s,
            "malformed": r.malformed,
            "unverified": r.unverified,
            "status": r.status,
            "rate": r.current_rate(),
            "curve": r.curve.iter().map(|(e, h)| [*e as f64, *h]).collect::<Vec<_>>(),
            "kind": kind,
            "simulable": kind.is_some() && r.front.is_some(),
            "limits": limits,
            "front_generation": r.front.as_ref().map(|f| f.generation),
        });
        if with_front {
            view["front"] = serde_json::to_value(&r.front).unwrap_or_default();
        }
        Some(view)
    }

    /// Point `index` of run `id`'s front (its position in the front message), with the run's problem.
    pub fn point(&self, id: &str, index: usize) -> Option<(&ProblemSpec, &FrontPoint)> {
        let r = self.runs.get(id)?;
        Some((r.problem.as_ref()?, r.front.as_ref()?.points.get(index)?))
    }

    /// Run `id`'s front as CSV (the header of `front.csv`, one row per member shown).
    pub fn front_csv(&self, id: &str) -> Option<String> {
        let front = self.runs.get(id)?.front.as_ref()?;
        let mut out = csv::Writer::from_writer(Vec::new());
        let header: Vec<&String> = front.variables.iter().chain(&front.objectives).chain(&front.constraints).collect();
        out.write_record(header).ok()?;
        for p in &front.points {
            out.write_record(p.x.iter().chain(&p.f).chain(&p.g).map(f64::to_string)).ok()?;
        }
        String::from_utf8(out.into_inner().ok()?).ok()
    }
}

#[cfg(test)]
mod tests {
    use crate::dashboard::board::Board;
    use crate::dashboard::board::tests::{TestRun, front_json};
    use crate::tap::Sample;

    #[test]
    fn a_runs_view_and_csv_show_what_it_sent() {
        let run = TestRun::new(1, "open");
        let mut b = Board::default();
        b.apply(0.0, Sample::Announced { run: run.id.clone(), meta: None });
        b.apply(1.0, run.status(10, true, 1));
        b.apply(2.0, run.put("front", front_json(10, 5).to_string().into_bytes()));
        let csv = b.front_csv(&run.id).unwrap();
        assert_eq!(csv.lines().count(), 6);
        assert!(csv.starts_with("k_s,c_s,max_seat_acc,max_roll,tyre_deflection\n"));
        let view = b.run_view(&run.id, true).unwrap();
        assert_eq!(view["phase"], "finished");
        assert_eq!(view["unverified"], 0);
        assert_eq!(view["front"]["points"].as_array().unwrap().len(), 5);
        assert_eq!(view["status"]["evaluations_per_s_mean"], 100.0);
        assert!(b.run_view(&run.id, false).unwrap().get("front").is_none());
        assert!(b.point(&run.id, 0).is_none(), "no meta: nothing to simulate with");
    }
}
