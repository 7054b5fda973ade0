"""Shows that thirteen checks of the test suite can fail: each on a copy of this checkout broken on purpose.

    python dev/mutation_check.py

For each mutation the checkout's ``src`` and ``tests`` (and the GRIMGEP docs page) are copied to a temporary
folder, one line is changed, and the test that must catch it runs there; the report says whether
it failed, as it must. The checkout itself is never changed.

* the import-rule checker with its comparison inverted (``>`` to ``<``);
* GRIMGEP that never fits (``end_epoch`` skips its update): the plug-in example test of docs/grimgep.md;
* a bad-input checker that no longer checks the exit status;
* the resume diff of ``grimgep train --resume`` that skips negated flags (``--no-tensorboard``);
* the embedders' registry that lets a built-in name be registered over;
* the fused SAC whose policy loss takes the twin critics' mean: the test against the plain SAC in
  float32, and the bfloat16 test built so that the min and the mean differ by far more than bf16's error;
* a count a test knows exactly: one training env too many; the sampler refreshed twice an epoch;
* a figure that draws the wrong values (its test reads the figure's lines, not the file's size);
* the reward VAE at half its learning rate (its test checks Adam's first step, not "any decrease");
* a type-only import that closes an import circle inside the training package;
* a sampler's metric written over a loop column (the columns' namespace check skipped).
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: (name, file, old text, new text, the test that must fail); the first is the control: no change, all pass
MUTATIONS = [
    (
        "control (no change)",
        "docs/grimgep.md",
        "",
        "",
        "tests/test_architecture.py::test_the_rule_catches_an_upward_import "
        "tests/test_architecture.py::test_plug_in_example_runs "
        "tests/test_bad_input.py::test_the_checkers_fail_on_good_input_and_on_vague_messages "
        "tests/test_bad_input.py::test_a_negated_flag_on_resume_is_applied_or_refused_never_ignored "
        "tests/test_registries.py::test_every_registry_refuses_built_in_names_and_replaces_yours "
        "tests/test_sac_plain.py::test_fused_sac_equals_the_plain_one_on_the_same_weights_batches_and_noise "
        "tests/test_sac_plain.py::test_bf16_policy_loss_takes_the_critics_min_not_their_mean "
        "tests/test_loop.py::test_trainer_closes_its_envs_on_every_exit "
        "tests/test_loop.py::test_loop_on_a_foreign_env_with_a_protocol_only_sampler_inside_grimgep "
        "tests/test_analysis.py::test_figures_draw_what_the_runs_logged "
        "tests/test_vae.py::test_a_training_step_is_adams_first_step_on_the_loss_and_is_seeded "
        "tests/test_architecture.py::test_no_import_circle_inside_a_package "
        "tests/test_columns.py::test_a_run_whose_sampler_would_overwrite_a_loop_column_stops_and_says_so",
    ),
    (
        "import rule inverted",
        "tests/test_architecture.py",
        "elif LAYERS[theirs] > LAYERS[mine]:",
        "elif LAYERS[theirs] < LAYERS[mine]:",
        "tests/test_architecture.py::test_the_rule_catches_an_upward_import",
    ),
    (
        "GRIMGEP never fits",
        "src/grimgep/grim/wrapper.py",
        "        record = self.update(outcome.images, outcome.reward_encode, outcome.rng, outcome.epoch)\n",
        "        record = ClusterRecord(epoch=outcome.epoch, n_clusters=0, alp=[0.0], probs=[1.0], sizes=[0])\n",
        "tests/test_architecture.py::test_plug_in_example_runs",
    ),
    (
        "bad-input checker ignores the exit status",
        "tests/test_bad_input.py",
        '    assert code != 0, f"{name}: accepted: {text[-2000:]}"\n',
        "",
        "tests/test_bad_input.py::test_the_checkers_fail_on_good_input_and_on_vague_messages",
    ),
    (
        "the resume diff skips negated flags",
        "src/grimgep/cli.py",
        'names = {dest.get(tok.split("=", 1)[0]) for tok in argv if tok.startswith("--")}',
        'names = {dest.get(tok.split("=", 1)[0]) for tok in argv if tok.startswith("--")'
        ' and not tok.startswith("--no-")}',
        "tests/test_bad_input.py::test_a_negated_flag_on_resume_is_applied_or_refused_never_ignored",
    ),
    (
        "a built-in embedder name can be registered over",
        "src/grimgep/grim/clustering.py",
        "    if name in BUILTIN_EMBEDDERS:\n",
        "    if False:\n",
        "tests/test_registries.py::test_every_registry_refuses_built_in_names_and_replaces_yours",
    ),
    (
        "the fused SAC's policy loss takes the critics' mean, not their min",
        "src/grimgep/imgep/sac.py",
        "policy_loss = (alpha * logp - q_pi.min(0).values).mean()",
        "policy_loss = (alpha * logp - q_pi.mean(0)).mean()",
        "tests/test_sac_plain.py::test_fused_sac_equals_the_plain_one_on_the_same_weights_batches_and_noise",
    ),
    (
        "the same, seen by the bfloat16 test built so that the min and the mean differ",
        "src/grimgep/imgep/sac.py",
        "policy_loss = (alpha * logp - q_pi.min(0).values).mean()",
        "policy_loss = (alpha * logp - q_pi.mean(0)).mean()",
        "tests/test_sac_plain.py::test_bf16_policy_loss_takes_the_critics_min_not_their_mean",
    ),
    (
        "a count the test knows: one training env too many (the test asked for at least as many closed)",
        "src/grimgep/training/parts.py",
        "parts.envs = make_vector_env(run.source.make, cfg.goals_per_epoch, one_per_process(parts.tool_env))",
        "parts.envs = make_vector_env(run.source.make, cfg.goals_per_epoch + 1, one_per_process(parts.tool_env))",
        "tests/test_loop.py::test_trainer_closes_its_envs_on_every_exit",
    ),
    (
        "a count the config fixes: the sampler refreshed twice after each VAE epoch (the test asked for >= 2)",
        "src/grimgep/training/epoch.py",
        "        self.parts.buffer.refresh_latents(self.encode)\n        self.refresh_sampler(epoch)\n",
        "        self.parts.buffer.refresh_latents(self.encode)\n        self.refresh_sampler(epoch)\n"
        "        self.refresh_sampler(epoch)\n",
        "tests/test_loop.py::test_loop_on_a_foreign_env_with_a_protocol_only_sampler_inside_grimgep",
    ),
    (
        "a figure that draws the wrong values (the test checked the files' sizes)",
        "src/grimgep/suite/plots.py",
        'ax.plot(ep, line, color=colors[m], label=f"{m.label} ({v.shape[0]})", lw=1.5)',
        'ax.plot(ep, 0.5 * line, color=colors[m], label=f"{m.label} ({v.shape[0]})", lw=1.5)',
        "tests/test_analysis.py::test_figures_draw_what_the_runs_logged",
    ),
    (
        "a type-only import that closes an import circle (resolve -> parts -> resolve)",
        "src/grimgep/training/resolve.py",
        "from grimgep.training.factories import SamplerFactory\n",
        "from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n"
        "    from grimgep.training.parts import SamplerFactory\n",
        "tests/test_architecture.py::test_no_import_circle_inside_a_package",
    ),
    (
        "a sampler's metric written over a loop column (the namespace check skipped)",
        "src/grimgep/training/record.py",
        "        C.check_sampler_metrics(r.report.metrics, type(self.parts.sampler).__name__)\n",
        "",
        "tests/test_columns.py::test_a_run_whose_sampler_would_overwrite_a_loop_column_stops_and_says_so",
    ),
    (
        "the reward VAE trained at half its learning rate (the test accepted any decrease of the loss)",
        "src/grimgep/imgep/vae.py",
        "self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)",
        "self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr / 2)",
        "tests/test_vae.py::test_a_training_step_is_adams_first_step_on_the_loss_and_is_seeded",
    ),
]


def main() -> int:
    ok = True
    for name, rel, old, new, test in MUTATIONS:
        with tempfile.TemporaryDirectory() as tmp:
            copy = pathlib.Path(tmp)
            for part in ("src", "tests"):
                shutil.copytree(ROOT / part, copy / part, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
            for f in ("docs/grimgep.md", "pyproject.toml"):
                (copy / f).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(ROOT / f, copy / f)
            target = copy / rel
            text = target.read_text()
            control = not old
            if not control and old not in text:
                print(f"{name}: the line to change is not in {rel} any more; update this script")
                ok = False
                continue
            target.write_text(text.replace(old, new, 1))
            env = {**os.environ, "PYTHONPATH": str(copy / "src")}
            res = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *test.split()],
                cwd=copy,
                env=env,
                capture_output=True,
                text=True,
            )
            failed = res.returncode != 0
            last = [line for line in res.stdout.splitlines() if line.strip()][-1:]
            if control:
                print(f"{name}: {'passed, as it must' if not failed else 'FAILED: the copy itself is broken'} ({last})")
                ok &= not failed
                continue
            print(f"{name}: {test} {'FAILED, as it must' if failed else 'PASSED: the check cannot fail'} ({last})")
            ok &= failed
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
