//! The gain check of Theorem 1: the eigenvalues of M = L + diag(delta) and every condition of
//! the theorem with its margin (positive when it holds).
//!
//! Because M is symmetric, each matrix inequality of the theorem holds exactly when the same
//! polynomial of every eigenvalue is positive; the margin reported for such a condition is the
//! smallest eigenvalue of the matrix expression, e.g. min_l ((gamma_v - theta_v) l^2 - gamma l).

use nalgebra::{DMatrix, SymmetricEigen, Vector3};
use serde::Serialize;

use crate::law::FormationLaw;

/// One condition of Theorem 1 (or of its premises).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Condition {
    /// The condition, written as an inequality.
    pub name: String,
    /// Whether it holds.
    pub holds: bool,
    /// By how much it holds (> 0) or fails (<= 0).
    pub margin: f64,
    /// Where the margin comes from (the worst pair, the smallest eigenvalue ...).
    pub detail: String,
}

/// The whole check.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TheoremReport {
    /// Eigenvalues of M = L + diag(delta), ascending.
    pub eigenvalues: Vec<f64>,
    /// Every condition, in the theorem's order after its premises.
    pub conditions: Vec<Condition>,
}

impl TheoremReport {
    /// True when every condition holds.
    pub fn ok(&self) -> bool {
        self.conditions.iter().all(|c| c.holds)
    }

    /// The conditions that fail.
    pub fn failures(&self) -> impl Iterator<Item = &Condition> {
        self.conditions.iter().filter(|c| !c.holds)
    }
}

fn condition(name: &str, margin: f64, detail: String) -> Condition {
    Condition {
        name: name.to_string(),
        holds: margin > 0.0 && margin.is_finite(),
        margin,
        detail,
    }
}

/// Ascending eigenvalues of a symmetric matrix.
fn eigenvalues(m: DMatrix<f64>) -> Vec<f64> {
    if m.is_empty() {
        return Vec::new();
    }
    let mut ev: Vec<f64> = SymmetricEigen::new(m).eigenvalues.iter().copied().collect();
    ev.sort_by(f64::total_cmp);
    ev
}

/// Largest graph whose Laplacian is decomposed densely for the connectivity margin.
pub const DENSE_LIMIT: usize = 1000;

/// Runs the check for `law` with the objects at `initial` when the law phase starts (drones
/// first, then obstacles, in the law's order); `names` names the same objects for the report.
pub fn check(law: &FormationLaw, initial: &[Vector3<f64>], names: &[String]) -> TheoremReport {
    let n = law.drones();
    let g = law.gains();
    let laplacian = law.graph().laplacian();
    let mut m = laplacian.clone();
    for (i, d) in law.delta().iter().enumerate() {
        m[(i, i)] += d;
    }
    let eig = eigenvalues(m);
    let mut out = Vec::new();

    // Connectivity is structural (the components); its margin is the algebraic connectivity
    // (2nd eigenvalue of L) for graphs small enough to decompose densely.
    let components = law.graph().components();
    let (connectivity, how) = if components.len() != 1 {
        (0.0, "not connected")
    } else if n == 1 || n > DENSE_LIMIT {
        (1.0, "connected (margin not computed for this size)")
    } else {
        let lap_eig = eigenvalues(laplacian);
        (
            lap_eig
                .get(1)
                .copied()
                .unwrap_or(0.0)
                .max(f64::MIN_POSITIVE),
            "margin is the algebraic connectivity (2nd eigenvalue of L)",
        )
    };
    out.push(condition(
        "graph connected",
        connectivity,
        format!("{} component(s); {how}", components.len()),
    ));
    let leaders = law.delta().iter().filter(|&&d| d > 0.0).count();
    out.push(condition(
        "some delta_i = 1",
        leaders as f64,
        format!("{leaders} drone(s) know the reference"),
    ));
    let l_min = eig.first().copied().unwrap_or(0.0);
    out.push(condition(
        "M = L + diag(delta) > 0",
        l_min,
        "smallest eigenvalue of M (Lemma 1)".to_string(),
    ));
    let positive = [
        ("gamma", g.gamma),
        ("gamma_p", g.gamma_p),
        ("gamma_v", g.gamma_v),
        ("theta_p", g.theta_p),
        ("theta_v", g.theta_v),
    ];
    let (least_name, least) = positive
        .iter()
        .copied()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or(("gamma", 0.0));
    out.push(condition(
        "gains positive",
        least,
        format!("smallest is {least_name} = {least}"),
    ));

    // mu_ij > Phi_ij(d_ij(0)) for every drone i and every other object j.
    let mut worst: Option<(f64, usize, usize, f64)> = None;
    for i in 0..n.min(initial.len()) {
        for (j, p_j) in initial.iter().enumerate() {
            if j == i {
                continue;
            }
            let z = law.zones().get(i, j);
            let d = (initial[i] - p_j).norm();
            // Phi(0) = mu exactly (A.7): coincident objects fail, whatever the rounding of f.
            let margin = if d < crate::law::control::COINCIDENT {
                0.0
            } else {
                z.mu - z.phi(d)
            };
            // The smallest margin (NaN counts as the worst); among equal margins (all pairs
            // beyond d_c), the closest pair.
            let worse = |w: &(f64, usize, usize, f64)| {
                margin.is_nan() || margin < w.0 || (margin == w.0 && d < w.3)
            };
            if !worst.is_some_and(|w| w.0.is_nan()) && worst.is_none_or(|w| worse(&w)) {
                worst = Some((margin, i, j, d));
            }
        }
    }
    let name = |k: usize| names.get(k).cloned().unwrap_or_else(|| format!("#{k}"));
    out.push(match worst {
        Some((margin, i, j, d)) => condition(
            "mu_ij > Phi_ij(d_ij(0))",
            margin,
            format!("worst pair {} - {} at {d:.3} m apart", name(i), name(j)),
        ),
        None => condition("mu_ij > Phi_ij(d_ij(0))", f64::MAX, "no pairs".to_string()),
    });

    out.push(condition(
        "gamma_p - theta_p > 0",
        g.gamma_p - g.theta_p,
        format!("gamma_p = {}, theta_p = {}", g.gamma_p, g.theta_p),
    ));
    let (k1, k2) = (g.gamma_v - g.theta_v, g.gamma_p + g.gamma_v * g.gamma);
    let min_over = |f: &dyn Fn(f64) -> f64| -> (f64, f64) {
        eig.iter()
            .map(|&l| (f(l), l))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap_or((0.0, 0.0))
    };
    let (m1, l1) = min_over(&|l| k1 * l * l - g.gamma * l);
    out.push(condition(
        "(gamma_v - theta_v) M^2 - gamma M > 0",
        m1,
        format!("smallest at eigenvalue {l1:.4}: needs (gamma_v - theta_v) l > gamma"),
    ));
    let (m2, l2) = min_over(&|l| k2 * l * l - g.gamma * g.gamma * l);
    out.push(condition(
        "(gamma_p + gamma_v gamma) M^2 - gamma^2 M > 0",
        m2,
        format!("smallest at eigenvalue {l2:.4}: needs (gamma_p + gamma_v gamma) l > gamma^2"),
    ));

    TheoremReport {
        eigenvalues: eig,
        conditions: out,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::{Gains, Graph, LawSpec, LegSpec, Reference, Shape, ZoneTable, Zones};

    fn law(graph: Graph, knows: Vec<bool>, gains: Gains) -> FormationLaw {
        let n = graph.len();
        FormationLaw::new(LawSpec {
            graph,
            knows_reference: knows,
            offsets: vec![Vector3::zeros(); n],
            shape: Shape::Constant,
            reference: Reference::new(
                [0.0; 3],
                &[LegSpec {
                    to: None,
                    until: 1.0,
                }],
            )
            .unwrap(),
            zones: ZoneTable::uniform(n, Zones::PAPER).unwrap(),
            gains,
            obstacles: 0,
        })
        .unwrap()
    }

    fn spread(n: usize) -> Vec<Vector3<f64>> {
        (0..n).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect()
    }

    #[test]
    fn paper_gains_pass_with_known_eigenvalues() {
        let l = law(
            Graph::complete(4, 1.0).unwrap(),
            vec![true, false, false, false],
            Gains::PAPER,
        );
        let r = check(&l, &spread(4), &[]);
        assert!(r.ok(), "{r:#?}");
        // M restricted to {e1, (e2+e3+e4)/sqrt 3} is [[4, -sqrt 3], [-sqrt 3, 1]]: (5 -+ sqrt 21)/2.
        let s21 = 21f64.sqrt();
        let expected = [(5.0 - s21) / 2.0, 4.0, 4.0, (5.0 + s21) / 2.0];
        for (a, b) in r.eigenvalues.iter().zip(expected) {
            assert!((a - b).abs() < 1e-12, "{:?}", r.eigenvalues);
        }
        let l0 = expected[0];
        let c = &r.conditions[6];
        assert!((c.margin - (1.7 * l0 * l0 - 0.2 * l0)).abs() < 1e-12);
    }

    #[test]
    fn gamma_p_below_theta_p_fails_that_condition_only() {
        let gains = Gains {
            gamma_p: 1.0,
            ..Gains::PAPER
        };
        let l = law(Graph::complete(4, 1.0).unwrap(), vec![true; 4], gains);
        let r = check(&l, &spread(4), &[]);
        let failed: Vec<_> = r.failures().map(|c| c.name.as_str()).collect();
        assert_eq!(failed, vec!["gamma_p - theta_p > 0"]);
        assert!((r.conditions[5].margin + 0.3).abs() < 1e-12);
    }

    #[test]
    fn coincident_start_fails_whatever_the_rounding() {
        // d_r 0.5, mu 0.9: f(0) rounds to just below mu; the check must still fail.
        let z = Zones {
            d_r: 0.5,
            d_c: 0.8,
            mu: 0.9,
            lambda: 1e-3,
        };
        let n = 2;
        let l = FormationLaw::new(LawSpec {
            graph: Graph::complete(n, 1.0).unwrap(),
            knows_reference: vec![true, false],
            offsets: vec![Vector3::zeros(); n],
            shape: Shape::Constant,
            reference: Reference::new(
                [0.0; 3],
                &[LegSpec {
                    to: None,
                    until: 1.0,
                }],
            )
            .unwrap(),
            zones: ZoneTable::uniform(n, z).unwrap(),
            gains: Gains::PAPER,
            obstacles: 0,
        })
        .unwrap();
        let r = check(&l, &[Vector3::zeros(), Vector3::zeros()], &[]);
        let mu = r
            .conditions
            .iter()
            .find(|c| c.name.starts_with("mu"))
            .unwrap();
        assert!(!mu.holds, "{mu:?}");
    }

    #[test]
    fn disconnected_leaderless_and_coincident_fail() {
        let g = Graph::from_edges(4, &[(0, 1, 1.0), (2, 3, 1.0)]).unwrap();
        let l = law(g, vec![false; 4], Gains::PAPER);
        let mut start = spread(4);
        start[1] = start[0];
        let names: Vec<String> = ["a", "b", "c", "d"].map(String::from).to_vec();
        let r = check(&l, &start, &names);
        let failed: Vec<_> = r.failures().map(|c| c.name.as_str()).collect();
        assert!(failed.contains(&"graph connected"));
        assert!(failed.contains(&"some delta_i = 1"));
        assert!(failed.contains(&"M = L + diag(delta) > 0"));
        let mu = r
            .conditions
            .iter()
            .find(|c| c.name.starts_with("mu"))
            .unwrap();
        assert!(!mu.holds && mu.detail.contains("a - b"), "{mu:?}");
    }
}
