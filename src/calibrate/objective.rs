//! The objectives a measurement log is fitted by, one per task and kind of log (with or without
//! ground truth).

/// The objective a log is fitted by.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Objective {
    /// Metric, with ground truth: the measurement errors `z − h(x)` under `N(0, R·Ψ^p)`.
    MetricErrors,
    /// Metric, without: the innovations `z − h(x̂)` under `N(0, H P Hᵀ + R·Ψ^p)`, with the logged
    /// estimates `x̂, P` (the one-step predictive likelihood, given the filter the robot ran).
    MetricInnovations,
    /// Metric, with ground truth: the estimator (the fit's `FitOptions::estimator`: the EKF, the
    /// iterated EKF or the unscented update) replayed through each `(run, target)` sequence with
    /// `R·Ψ^p`, from its logged prior; the truth under `N(x̂, P)` after every update (the filter's
    /// own consistency, which the other objectives reach only through the measurement model).
    MetricFilter,
    /// Semantic, with ground truth: `ln` of the true class's probability after the tempered fusion
    /// of the logged belief, `α = 1/Ψ^p`.
    SemanticTruth,
    /// Semantic, without: `ln` of the probability, after that fusion, of the class the next
    /// measurement of the same target (same run) ranks first.
    SemanticNext,
}

impl Objective {
    pub fn describe(self) -> &'static str {
        match self {
            Objective::MetricErrors => "Gaussian log-likelihood of the measurement errors z - h(x) under R·Ψ^p (ground truth)",
            Objective::MetricInnovations => "Gaussian log-likelihood of the innovations under H P Hᵀ + R·Ψ^p (logged estimates)",
            Objective::MetricFilter => {
                "Gaussian log-likelihood of the truth under the posteriors of the estimator replayed with R·Ψ^p (ground truth)"
            }
            Objective::SemanticTruth => "log-probability of the true class after the fusion x·z^(1/Ψ^p) (ground truth)",
            Objective::SemanticNext => {
                "log-probability, after the fusion x·z^(1/Ψ^p), of the class the next measurement of the target ranks first"
            }
        }
    }
}
