//! Quality indicators: exact hypervolume (2-D sweep; N-D by slicing) and IGD.

/// Hypervolume dominated by `points` (minimisation) and bounded by `reference`.
/// Points that do not strictly dominate the reference contribute nothing.
pub fn hypervolume(points: &[Vec<f64>], reference: &[f64]) -> f64 {
    let inside: Vec<&[f64]> =
        points.iter().map(Vec::as_slice).filter(|p| p.iter().zip(reference).all(|(x, r)| x < r)).collect();
    hv_recursive(inside, reference)
}

fn hv_recursive(mut points: Vec<&[f64]>, reference: &[f64]) -> f64 {
    let d = reference.len();
    if points.is_empty() {
        return 0.0;
    }
    if d == 1 {
        return reference[0] - points.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
    }
    if d == 2 {
        points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let mut volume = 0.0;
        let mut lowest_f2 = reference[1];
        for p in points {
            if p[1] < lowest_f2 {
                volume += (reference[0] - p[0]) * (lowest_f2 - p[1]);
                lowest_f2 = p[1];
            }
        }
        return volume;
    }
    // Slice along the last objective: between consecutive levels, the points at or below a level
    // dominate a (d-1)-dimensional hypervolume.
    points.sort_by(|a, b| a[d - 1].total_cmp(&b[d - 1]));
    let mut volume = 0.0;
    for i in 0..points.len() {
        let top = if i + 1 < points.len() { points[i + 1][d - 1] } else { reference[d - 1] };
        let height = top - points[i][d - 1];
        if height > 0.0 {
            let projected: Vec<&[f64]> = points[..=i].iter().map(|p| &p[..d - 1]).collect();
            volume += height * hv_recursive(projected, &reference[..d - 1]);
        }
    }
    volume
}

/// Inverted generational distance: mean distance from each reference-front point to the nearest
/// point of `front`.
pub fn igd(front: &[Vec<f64>], reference_front: &[Vec<f64>]) -> f64 {
    if front.is_empty() {
        return f64::INFINITY;
    }
    let total: f64 = reference_front
        .iter()
        .map(|r| {
            front
                .iter()
                .map(|p| p.iter().zip(r).map(|(a, b)| (a - b) * (a - b)).sum::<f64>())
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .sum();
    total / reference_front.len() as f64
}

/// Maps objectives to [0, 1] by an ideal and a nadir point (the hypervolume reference is then 1.1).
pub fn normalise(points: &[Vec<f64>], ideal: &[f64], nadir: &[f64]) -> Vec<Vec<f64>> {
    points
        .iter()
        .map(|p| p.iter().zip(ideal.iter().zip(nadir)).map(|(v, (lo, hi))| (v - lo) / (hi - lo)).collect())
        .collect()
}

/// The hypervolume reference in normalised objectives.
pub const NORMALISED_REFERENCE: f64 = 1.1;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hypervolume_of_known_sets() {
        let r = [1.0, 1.0];
        assert_eq!(hypervolume(&[vec![0.5, 0.5]], &r), 0.25);
        assert_eq!(hypervolume(&[vec![0.0, 0.5], vec![0.5, 0.0]], &r), 0.75);
        // dominated and outside points add nothing
        assert_eq!(hypervolume(&[vec![0.0, 0.5], vec![0.5, 0.0], vec![0.6, 0.6], vec![2.0, 0.0]], &r), 0.75);
        // 3-D: two boxes overlapping in a unit cube
        let v = hypervolume(&[vec![0.0, 0.0, 0.5], vec![0.5, 0.5, 0.0]], &[1.0, 1.0, 1.0]);
        assert!((v - (0.5 + 0.25 - 0.125)).abs() < 1e-15, "{v}");
        // 3-D agrees with 2-D when the third objective is constant
        let pts: Vec<Vec<f64>> = (0..20).map(|i| vec![i as f64 / 20.0, 1.0 - (i as f64 / 20.0).sqrt(), 0.0]).collect();
        let flat: Vec<Vec<f64>> = pts.iter().map(|p| p[..2].to_vec()).collect();
        let (a, b) = (hypervolume(&pts, &[1.1, 1.1, 1.0]), hypervolume(&flat, &[1.1, 1.1]));
        assert!((a - b).abs() < 1e-12, "{a} {b}");
    }

    #[test]
    fn igd_is_zero_on_the_reference_and_grows_with_distance() {
        let front = vec![vec![0.0, 1.0], vec![1.0, 0.0]];
        assert_eq!(igd(&front, &front), 0.0);
        assert!((igd(&[vec![0.0, 1.0]], &front) - 2f64.sqrt() / 2.0).abs() < 1e-15);
    }
}
