"""The experiment suite: named experiments, sweeps, analysis, figures, galleries, evaluation."""
