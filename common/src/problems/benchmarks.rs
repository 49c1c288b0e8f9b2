//! The standard benchmark problems (ZDT1-4, ZDT6, BNH, OSY) and their analytic Pareto fronts,
//! with the normalisations of optimizers.md section 3.1.

use serde::{Deserialize, Serialize};

use super::{Evaluation, Problem, check_vector, finite_scores};

/// The standard benchmark problems.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Benchmark {
    Zdt1,
    Zdt2,
    Zdt3,
    Zdt4,
    Zdt6,
    Bnh,
    Osy,
}

impl Benchmark {
    pub const ALL: [Benchmark; 7] = [Self::Zdt1, Self::Zdt2, Self::Zdt3, Self::Zdt4, Self::Zdt6, Self::Bnh, Self::Osy];

    pub fn name(self) -> &'static str {
        match self {
            Self::Zdt1 => "zdt1",
            Self::Zdt2 => "zdt2",
            Self::Zdt3 => "zdt3",
            Self::Zdt4 => "zdt4",
            Self::Zdt6 => "zdt6",
            Self::Bnh => "bnh",
            Self::Osy => "osy",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.name() == name)
    }

    fn n_vars(self) -> usize {
        match self {
            Self::Zdt1 | Self::Zdt2 | Self::Zdt3 => 30,
            Self::Zdt4 | Self::Zdt6 => 10,
            Self::Bnh => 2,
            Self::Osy => 6,
        }
    }

    /// Objectives and constraints (g <= 0) of one design vector.
    pub fn evaluate(self, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
        use std::f64::consts::PI;
        let n = x.len() as f64;
        let tail = || x[1..].iter().sum::<f64>();
        match self {
            Self::Zdt1 | Self::Zdt2 | Self::Zdt3 => {
                let f1 = x[0];
                let g = 1.0 + 9.0 * tail() / (n - 1.0);
                let r = f1 / g;
                let h = match self {
                    Self::Zdt1 => 1.0 - r.sqrt(),
                    Self::Zdt2 => 1.0 - r * r,
                    _ => 1.0 - r.sqrt() - r * libm::sin(10.0 * PI * f1),
                };
                (vec![f1, g * h], vec![])
            }
            Self::Zdt4 => {
                let f1 = x[0];
                let g = 1.0
                    + 10.0 * (n - 1.0)
                    + x[1..].iter().map(|xi| xi * xi - 10.0 * libm::cos(4.0 * PI * xi)).sum::<f64>();
                (vec![f1, g * (1.0 - (f1 / g).sqrt())], vec![])
            }
            Self::Zdt6 => {
                let f1 = 1.0 - libm::exp(-4.0 * x[0]) * libm::pow(libm::sin(6.0 * PI * x[0]), 6.0);
                let g = 1.0 + 9.0 * libm::pow(tail() / (n - 1.0), 0.25);
                (vec![f1, g * (1.0 - (f1 / g).powi(2))], vec![])
            }
            Self::Bnh => {
                let (a, b) = (x[0], x[1]);
                let f = vec![4.0 * a * a + 4.0 * b * b, (a - 5.0).powi(2) + (b - 5.0).powi(2)];
                // Constraints scaled to comparable magnitudes, as in pymoo (same feasible set).
                let g = vec![
                    ((a - 5.0).powi(2) + b * b - 25.0) / 25.0,
                    (7.7 - (a - 8.0).powi(2) - (b + 3.0).powi(2)) / 7.7,
                ];
                (f, g)
            }
            Self::Osy => {
                let f1 = -(25.0 * (x[0] - 2.0).powi(2)
                    + (x[1] - 2.0).powi(2)
                    + (x[2] - 1.0).powi(2)
                    + (x[3] - 4.0).powi(2)
                    + (x[4] - 1.0).powi(2));
                let f2 = x.iter().map(|v| v * v).sum();
                // Scaled as in pymoo, so that no constraint dominates the total violation.
                let g = vec![
                    -(x[0] + x[1] - 2.0) / 2.0,
                    -(6.0 - x[0] - x[1]) / 4.0,
                    -(2.0 - x[1] + x[0]) / 2.0,
                    -(2.0 - x[0] + 3.0 * x[1]) / 4.0,
                    -(4.0 - (x[2] - 3.0).powi(2) - x[3]) / 4.0,
                    -((x[4] - 3.0).powi(2) + x[5] - 4.0) / 4.0,
                ];
                (vec![f1, f2], g)
            }
        }
    }
}

/// Keeps the non-dominated points of a 2-objective set (sorted by f1).
fn non_dominated_2d(mut points: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let mut front: Vec<Vec<f64>> = Vec::new();
    for p in points {
        if front.last().is_none_or(|last| p[1] < last[1]) {
            front.push(p);
        }
    }
    front
}

fn linspace(a: f64, b: f64, n: usize) -> impl Iterator<Item = f64> {
    (0..n).map(move |i| a + (b - a) * i as f64 / (n - 1) as f64)
}

impl Problem for Benchmark {
    fn id(&self) -> String {
        self.name().to_string()
    }

    fn variable_names(&self) -> Vec<String> {
        (1..=self.n_vars()).map(|i| format!("x{i}")).collect()
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        match self {
            Self::Zdt1 | Self::Zdt2 | Self::Zdt3 | Self::Zdt6 => vec![(0.0, 1.0); self.n_vars()],
            Self::Zdt4 => std::iter::once((0.0, 1.0)).chain(std::iter::repeat_n((-5.0, 5.0), 9)).collect(),
            Self::Bnh => vec![(0.0, 5.0), (0.0, 3.0)],
            Self::Osy => vec![(0.0, 10.0), (0.0, 10.0), (1.0, 5.0), (0.0, 6.0), (1.0, 5.0), (0.0, 10.0)],
        }
    }

    fn objective_names(&self) -> Vec<String> {
        vec!["f1".into(), "f2".into()]
    }

    fn constraint_names(&self) -> Vec<String> {
        let n = match self {
            Self::Bnh => 2,
            Self::Osy => 6,
            _ => 0,
        };
        (1..=n).map(|i| format!("g{i}")).collect()
    }

    fn evaluate_batch(&self, xs: &[Vec<f64>]) -> Vec<Evaluation> {
        xs.iter()
            .map(|x| {
                check_vector(x, self.n_vars())?;
                let (f, g) = self.evaluate(x);
                finite_scores(f, g)
            })
            .collect()
    }

    /// The conventions of optimizers.md section 3.1 (ZDT3 shifted by 1 in f2; BNH and OSY by the
    /// true front's ideal and nadir).
    fn normalisation(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        Some(match self {
            Self::Zdt1 | Self::Zdt2 | Self::Zdt4 => (vec![0.0, 0.0], vec![1.0, 1.0]),
            Self::Zdt3 => (vec![0.0, -1.0], vec![1.0, 0.0]),
            Self::Zdt6 => (vec![0.0, 0.0], vec![1.0, 1.0]),
            Self::Bnh => (vec![0.0, 4.0], vec![136.0, 50.0]),
            Self::Osy => (vec![-274.0, 4.0], vec![-42.0, 76.0]),
        })
    }

    fn pareto_front(&self) -> Option<Vec<Vec<f64>>> {
        const N: usize = 100_001;
        Some(match self {
            Self::Zdt1 | Self::Zdt4 => linspace(0.0, 1.0, N).map(|f| vec![f, 1.0 - f.sqrt()]).collect(),
            Self::Zdt2 => linspace(0.0, 1.0, N).map(|f| vec![f, 1.0 - f * f]).collect(),
            Self::Zdt3 => non_dominated_2d(
                linspace(0.0, 1.0, N)
                    .map(|f| vec![f, 1.0 - f.sqrt() - f * libm::sin(10.0 * std::f64::consts::PI * f)])
                    .collect(),
            ),
            Self::Zdt6 => {
                let f_min = 0.280_775_319_1;
                linspace(f_min, 1.0, N).map(|f| vec![f, 1.0 - f * f]).collect()
            }
            Self::Bnh => {
                let mut x: Vec<[f64; 2]> = linspace(0.0, 3.0, 60_001).map(|v| [v, v]).collect();
                x.extend(linspace(3.0, 5.0, 40_001).skip(1).map(|v| [v, 3.0]));
                x.iter().map(|x| self.evaluate(x).0).collect()
            }
            Self::Osy => {
                // The five Pareto-optimal segments of Deb (2001).
                let m = 2000;
                let mut x: Vec<[f64; 6]> = Vec::new();
                x.extend(linspace(1.0, 5.0, m).map(|x3| [5.0, 1.0, x3, 0.0, 5.0, 0.0]));
                x.extend(linspace(1.0, 5.0, m).map(|x3| [5.0, 1.0, x3, 0.0, 1.0, 0.0]));
                x.extend(linspace(4.056, 5.0, m).map(|x1| [x1, (x1 - 2.0) / 3.0, 1.0, 0.0, 1.0, 0.0]));
                x.extend(linspace(1.0, 3.732, m).map(|x3| [0.0, 2.0, x3, 0.0, 1.0, 0.0]));
                x.extend(linspace(0.0, 1.0, m).map(|x1| [x1, 2.0 - x1, 1.0, 0.0, 1.0, 0.0]));
                non_dominated_2d(x.iter().map(|x| self.evaluate(x).0).collect())
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn benchmark_fronts_lie_on_their_problems() {
        // a point of each front is reachable: evaluate the known optimal x and compare
        let x: Vec<f64> = std::iter::once(0.25).chain(std::iter::repeat_n(0.0, 29)).collect();
        assert_eq!(Benchmark::Zdt1.evaluate(&x).0, vec![0.25, 0.5]);
        let (f, g) = Benchmark::Osy.evaluate(&[5.0, 1.0, 5.0, 0.0, 5.0, 0.0]);
        assert_eq!(f, vec![-274.0, 76.0]);
        assert!(g.iter().all(|&g| g <= 1e-12), "{g:?}");
        let front = Benchmark::Osy.pareto_front().unwrap();
        assert!(front.len() > 9_000);
        let (f1_min, f2_max) = (front[0][0], front[0][1]);
        assert!((f1_min + 274.0).abs() < 1e-9 && (f2_max - 76.0).abs() < 1e-9);
        let last = front.last().unwrap();
        assert!((last[0] + 42.0).abs() < 1e-9 && (last[1] - 4.0).abs() < 1e-9, "{last:?}");
    }
}
