//! The next-best-view comparison is shown to fail: a wrong choice, a right choice with a wrong
//! utility, and a NaN utility are all caught; the right answer passes.

use permap::model::gain;
use permap::testkit::{verify, workloads};
use permap::{Best, Task};

#[test]
fn compare_best_catches_a_wrong_choice() {
    for (i, task) in [(0usize, Task::Metric), (1, Task::Semantic), (2, Task::Metric), (3, Task::Semantic)] {
        let (scene, _, _, _) = verify::workload(5, i);
        let cands = workloads::random_candidates(&scene, 500, 77 + i as u64);
        let reference = gain::utilities(&scene, &cands, task);
        let (best, u_best) = gain::best(&reference).expect("candidates");
        assert!(u_best > 0.0, "the test needs a scene where some candidate sees a target");

        let right = verify::compare_best(Best { index: best, utility: u_best }, &scene, &cands, task, &reference);
        assert!(right.passed(), "{task:?}: the right choice must pass: {}", right.summary());

        // The worst candidate is far from a tie with the best.
        let (worst, u_worst) = reference.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).map(|(j, &u)| (j, u)).unwrap();
        assert!(u_best - u_worst > 1e-2);
        let wrong = verify::compare_best(Best { index: worst, utility: u_worst }, &scene, &cands, task, &reference);
        assert!(!wrong.passed(), "{task:?}: choosing candidate {worst} instead of {best} must fail");

        let wrong_value =
            verify::compare_best(Best { index: best, utility: u_best * 1.01 + 1e-3 }, &scene, &cands, task, &reference);
        assert!(!wrong_value.passed(), "{task:?}: a wrong utility for the right index must fail");

        let nan = verify::compare_best(Best { index: best, utility: f64::NAN }, &scene, &cands, task, &reference);
        assert!(!nan.passed(), "{task:?}: a NaN utility must fail");
    }
}
