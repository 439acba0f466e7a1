//! `asterism bench survey-solver`: the survey adjustment's linear solve — the arrow solve the
//! server runs (block-bidiagonal pose Cholesky, dense LED Schur complement) beside general
//! solvers on the very same damped normal equations: nalgebra-sparse's sparse Cholesky
//! (`CscCholesky`, a CSparse port without fill-reducing ordering) with the unknowns in the
//! arrow's order (poses, then LEDs) and in the opposite order, and nalgebra's dense Cholesky.
//! The problems are synthetic sites (`survey::synthetic`: n × n three-LED landmarks, a lawnmower
//! path, 1 % odometry scale error, 1 mrad bearings) at the start of the adjustment.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use nalgebra::{DMatrix, DVector};
use nalgebra_sparse::factorization::CscCholesky;
use nalgebra_sparse::{CooMatrix, CscMatrix};
use serde::Serialize;

use asterism_localize::survey::adjust::{AdjustParams, LinearSystem};
use asterism_localize::survey::{SurveyParams, initial_problem, synthetic};

use crate::bench::stats::median;

/// What to run.
#[derive(Debug, Clone)]
pub struct SolverOptions {
    /// Grid sizes (landmarks per side).
    pub sizes: Vec<usize>,
    /// Timed runs per solver; the median is reported.
    pub repeat: usize,
    /// Unknowns above which the dense and the LEDs-first solvers are skipped (their time grows
    /// with the cube of the unknowns, or of the poses).
    pub max_dense_unknowns: usize,
    /// Write the report as JSON here.
    pub json: Option<PathBuf>,
    /// Write the SVG plot here.
    pub plot: Option<PathBuf>,
}

/// One problem size.
#[derive(Debug, Clone, Serialize)]
pub struct SolverRow {
    /// Landmarks, keyframes, LEDs and unknowns.
    pub landmarks: usize,
    pub keyframes: usize,
    pub leds: usize,
    pub unknowns: usize,
    /// Median times, ms (`None`: skipped).
    pub arrow_ms: f64,
    pub sparse_ms: f64,
    pub sparse_leds_first_ms: Option<f64>,
    pub dense_ms: Option<f64>,
    /// Largest ‖x − x_arrow‖ / ‖x_arrow‖ over the peers that ran.
    pub max_relative_difference: f64,
}

/// The report.
#[derive(Debug, Clone, Serialize)]
pub struct SolverReport {
    pub machine: String,
    pub command: String,
    pub rows: Vec<SolverRow>,
}

/// Runs the benchmark, prints the table, writes the JSON and the plot.
pub fn run(opts: &SolverOptions) -> anyhow::Result<SolverReport> {
    anyhow::ensure!(
        opts.sizes.iter().all(|n| (2..=12).contains(n)),
        "--sizes must be in 2..=12 (the matrix is also laid out dense: 0.5 GB at 11)"
    );
    anyhow::ensure!(
        (1..=100).contains(&opts.repeat),
        "--repeat must be in 1..=100"
    );
    let mut rows = Vec::new();
    for &n in &opts.sizes {
        rows.push(one_size(n, opts)?);
    }
    let report = SolverReport {
        machine: crate::bench::fleet::machine(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
        rows,
    };
    println!("{}", table(&report));
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &opts.plot {
        plot(path, &report.rows)?;
    }
    Ok(report)
}

fn one_size(n: usize, opts: &SolverOptions) -> anyhow::Result<SolverRow> {
    let site = synthetic::grid_site(n);
    let frames = synthetic::frames(&synthetic::grid_path(n), &site, 7);
    let params = SurveyParams {
        landmark_spread_m: 0.3,
        ..SurveyParams::default()
    };
    let problem = initial_problem(&frames, &params);
    let system = LinearSystem::new(&problem, &AdjustParams::default(), 1e-4)?;
    let (arrow_ms, x) = timed_median(opts.repeat, || system.arrow())?;
    let (h, b) = system.dense();
    let unknowns = system.unknowns();
    let poses_first: Vec<usize> = (0..unknowns).collect();
    let sparse = Reordered::new(&h, &b, &poses_first);
    let (sparse_ms, xs) = timed_median(opts.repeat, || sparse.solve())?;
    let mut differences = vec![relative(&xs, &x)];
    let small = unknowns <= opts.max_dense_unknowns;
    let sparse_leds_first_ms = if small {
        let pose_unknowns = 3 * problem.poses.len();
        let leds_first: Vec<usize> = (pose_unknowns..unknowns).chain(0..pose_unknowns).collect();
        let system = Reordered::new(&h, &b, &leds_first);
        let (ms, xl) = timed_median(opts.repeat, || system.solve())?;
        differences.push(relative(&xl, &x));
        Some(ms)
    } else {
        None
    };
    let dense_ms = if small {
        let (ms, xd) = timed_median(opts.repeat, || h.clone().cholesky().map(|c| c.solve(&b)))?;
        differences.push(relative(&xd, &x));
        Some(ms)
    } else {
        None
    };
    Ok(SolverRow {
        landmarks: site.len(),
        keyframes: problem.poses.len(),
        leds: problem.leds.len(),
        unknowns,
        arrow_ms,
        sparse_ms,
        sparse_leds_first_ms,
        dense_ms,
        max_relative_difference: differences.into_iter().fold(0.0, f64::max),
    })
}

/// The median wall time (ms) of `repeat` runs of `solve`, and its answer.
fn timed_median(
    repeat: usize,
    mut solve: impl FnMut() -> Option<DVector<f64>>,
) -> anyhow::Result<(f64, DVector<f64>)> {
    let mut times = Vec::with_capacity(repeat);
    let mut answer = None;
    for _ in 0..repeat {
        let t = Instant::now();
        let x = solve().context("the system is not positive definite")?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        answer = Some(x);
    }
    Ok((median(times), answer.context("no run")?))
}

/// `h x = b` for nalgebra-sparse, the unknowns taken in `order` (`order[i]` is the original index
/// of the i-th unknown); built once, outside the timing.
struct Reordered<'a> {
    csc: CscMatrix<f64>,
    rhs: DMatrix<f64>,
    order: &'a [usize],
}

impl<'a> Reordered<'a> {
    fn new(h: &DMatrix<f64>, b: &DVector<f64>, order: &'a [usize]) -> Self {
        let n = order.len();
        let mut coo = CooMatrix::new(n, n);
        for (j, &oj) in order.iter().enumerate() {
            for (i, &oi) in order.iter().enumerate() {
                let v = h[(oi, oj)];
                if v != 0.0 {
                    coo.push(i, j, v);
                }
            }
        }
        Self {
            csc: CscMatrix::from(&coo),
            rhs: DMatrix::from_fn(n, 1, |i, _| b[order[i]]),
            order,
        }
    }

    /// Factors (symbolic and numeric) and solves, in the original order.
    fn solve(&self) -> Option<DVector<f64>> {
        let y = CscCholesky::factor(&self.csc).ok()?.solve(&self.rhs);
        let mut x = DVector::zeros(self.order.len());
        for (i, &oi) in self.order.iter().enumerate() {
            x[oi] = y[(i, 0)];
        }
        Some(x)
    }
}

fn relative(x: &DVector<f64>, reference: &DVector<f64>) -> f64 {
    (x - reference).norm() / reference.norm().max(1e-300)
}

/// The table.
pub fn table(r: &SolverReport) -> String {
    let ms = |v: Option<f64>| v.map_or("—".into(), |v| format!("{v:.1}"));
    let mut t = String::from(
        "| landmarks | keyframes | LEDs | unknowns | arrow (ms) | sparse Cholesky, arrow order (ms) | sparse Cholesky, LEDs first (ms) | dense Cholesky (ms) | sparse / arrow | max rel. difference |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for row in &r.rows {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} | {:.1} | {} | {} | ×{:.1} | {:.1e} |\n",
            row.landmarks,
            row.keyframes,
            row.leds,
            row.unknowns,
            row.arrow_ms,
            row.sparse_ms,
            ms(row.sparse_leds_first_ms),
            ms(row.dense_ms),
            row.sparse_ms / row.arrow_ms,
            row.max_relative_difference,
        ));
    }
    t.push_str(&format!("machine: {}\n", r.machine));
    t
}

fn plot(path: &std::path::Path, rows: &[SolverRow]) -> anyhow::Result<()> {
    let series = |name: &str, f: &dyn Fn(&SolverRow) -> Option<f64>| {
        let points = rows
            .iter()
            .filter_map(|r| Some((r.unknowns as f64, f(r)?)))
            .collect();
        (name.to_owned(), points)
    };
    let all = [
        series("arrow solve", &|r| Some(r.arrow_ms)),
        series("sparse Cholesky, arrow order", &|r| Some(r.sparse_ms)),
        series("sparse Cholesky, LEDs first", &|r| r.sparse_leds_first_ms),
        series("dense Cholesky", &|r| r.dense_ms),
    ];
    crate::bench::plots::lines_svg(
        path,
        "Survey adjustment: one linear solve",
        "unknowns",
        "median time (ms)",
        &all,
    )?;
    Ok(())
}
