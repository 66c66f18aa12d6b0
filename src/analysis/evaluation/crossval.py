"""Cross-validation for small corpora: every fold trains Λ_g, Λ_p, Γ_gp and the IOHMM on its own
training recordings, and Table 1 pools the held-out frames of all folds.

``folds`` (notebook 05's parameter)
    ``0``: the manifest's train/test split (one fold, the models of notebooks 02–03);
    ``k >= 2``: k-fold over all recordings with pose (split ``train`` or ``test``), by
    recording: the recordings, in manifest order, are permuted with ``seed`` and cut into k
    nearly equal groups (:func:`numpy.array_split`), each held out once;
    ``-1``: leave one recording out (k = number of recordings with pose).
    Every fold needs at least one training recording, so ``k`` is at most the number of
    recordings with pose. ``folds = -1`` costs about one full analysis per recording.

The training recipe is that of notebooks 02 and 03 (:func:`train_bundle`), with their settings
(recorded in ``stage1_summary.json`` / ``stage2_summary.json`` under ``"training"``), so a fold
differs from the main run only in which recordings it learns from. Evaluation is
:func:`analysis.evaluation.table1.evaluate_folds`.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from analysis import models
from analysis.core.errors import ParameterError
from analysis.evaluation.table1 import Fold, HeldOutRecording
from analysis.hmm.parallel import ParallelHMM
from analysis.features.gesture import gesture_features

__all__ = ["fold_splits", "train_bundle", "make_folds", "STAGE1_KEYS", "STAGE2_KEYS"]

#: training settings of notebook 02 (Stage I) and 03 (Stage II) that a fold reuses
STAGE1_KEYS = ("gesture_branches", "gesture_states", "prosody_branches", "prosody_states",
               "covariance", "n_init", "max_iter", "tol", "backend")
STAGE2_KEYS = ("joint_branches", "joint_states", "iohmm_states", "n_init", "max_iter", "tol")


def fold_splits(ids: Sequence[str], folds: int, *, train: Sequence[str] = (),
                test: Sequence[str] = (), seed: int = 0) -> list[tuple[list[str], list[str]]]:
    """(train ids, held-out ids) of every fold (module docstring).

    >>> fold_splits(["a", "b", "c"], -1)
    [(['b', 'c'], ['a']), (['a', 'c'], ['b']), (['a', 'b'], ['c'])]
    """
    ids = list(ids)
    if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)):
        raise ParameterError(f"folds={folds!r} must be an integer: 0 (manifest split), k >= 2 "
                             "(k-fold by recording) or -1 (leave one out)")
    if folds == 0:
        if not train or not test:
            raise ParameterError("folds=0 uses the manifest's split, which needs train and test "
                                 "recordings")
        return [(list(train), list(test))]
    k = len(ids) if folds == -1 else int(folds)
    if k < 2 or folds < -1:
        raise ParameterError(f"folds={folds}: use 0, -1 or k >= 2")
    if k > len(ids):
        raise ParameterError(f"folds={folds}: only {len(ids)} recordings have pose; use at most "
                             f"{len(ids)} folds (or -1, leave one out)")
    order = list(range(len(ids))) if folds == -1 else list(np.random.default_rng(
        [int(seed), 5]).permutation(len(ids)))
    groups = [sorted(g.tolist()) for g in np.array_split(np.asarray(order), k)]
    return [([ids[i] for i in range(len(ids)) if i not in g], [ids[i] for i in g])
            for g in groups]


def train_bundle(angles: Mapping[str, np.ndarray], prosody: Mapping[str, np.ndarray],
                 train_ids: Sequence[str], *, stage1: Mapping, stage2: Mapping, seed: int = 0,
                 fps: float, prosody_params: Mapping | None = None,
                 lambda_g: ParallelHMM | None = None) -> models.ModelBundle:
    """Notebooks 02 and 03 on ``train_ids``: Λ_g, Λ_p, labels, Γ_gp, IOHMM, controls' statistics.

    Parameters
    ----------
    angles : {id: ndarray (n_frames, 3)} degrees at ``fps``
    prosody : {id: ndarray (n_100, 3)} f^p at 100 Hz
    stage1, stage2 : dict
        Settings with the keys :data:`STAGE1_KEYS` / :data:`STAGE2_KEYS` (missing keys take
        the notebooks' defaults).
    lambda_g : ParallelHMM, optional
        Λ_g of an earlier call with the same ``angles``, ``train_ids``, ``stage1`` and ``seed``,
        reused instead of refitted: the bundle is the same, bit for bit, since Λ_g sees only the
        angles. For controls that re-pair the audio (the mismatched pairs: each pose with another
        recording's prosody), where only Λ_p and Stage II change. Its branches and states must
        match ``stage1``; that it was fitted on these recordings is the caller's promise.
    """
    s1 = {"gesture_branches": 5, "gesture_states": 10, "prosody_branches": 5,
          "prosody_states": 5, "covariance": "full", "n_init": 3, "max_iter": 50, "tol": 1e-4,
          "backend": None, **dict(stage1)}
    s2 = {"joint_branches": 6, "joint_states": 4, "iohmm_states": 24, "n_init": 3,
          "max_iter": 100, "tol": 1e-4, **dict(stage2)}
    if not train_ids:
        raise ParameterError("a fold needs at least one training recording")
    fit1 = dict(n_init=s1["n_init"], max_iter=s1["max_iter"], tol=s1["tol"], backend=s1["backend"])
    gesture = dict(n_branches=s1["gesture_branches"], n_states=s1["gesture_states"],
                   covariance=s1["covariance"], random_state=seed, **fit1)
    prosody_model = dict(n_branches=s1["prosody_branches"], n_states=s1["prosody_states"],
                         covariance=s1["covariance"], random_state=seed, **fit1)
    if lambda_g is None:
        lg, lp = models.train_stage1(  # side by side: the same models as one fit after the other
            [angles[i] for i in train_ids], [prosody[i] for i in train_ids], fps=fps,
            gesture=gesture, prosody_model=prosody_model)
    else:
        if (lambda_g.n_branches, lambda_g.n_states) != (s1["gesture_branches"], s1["gesture_states"]):
            raise ParameterError(
                f"train_bundle(lambda_g=...): the Λ_g given has {lambda_g.n_branches} branches × "
                f"{lambda_g.n_states} states, the settings ask for {s1['gesture_branches']} × "
                f"{s1['gesture_states']}: pass the Λ_g of a call with the same stage1 settings, "
                "or none (it is then fitted)")
        lg = lambda_g
        lp = models.train_prosody_model([prosody[i] for i in train_ids], **prosody_model)
    lab_g = [lg.branch_labels(gesture_features(angles[i])) for i in train_ids]
    lab_p = [models.prosody_labels_at_gesture_rate(lp, prosody[i], angles[i].shape[0], fps=fps)
             for i in train_ids]
    fit2 = dict(n_init=s2["n_init"], max_iter=s2["max_iter"], tol=s2["tol"], random_state=seed)
    gg, io = models.train_stage2(  # side by side: the same models as one fit after the other
        [models.joint_label_stream(g, p) for g, p in zip(lab_g, lab_p)], lab_p, lab_g,
        n_gesture=lg.n_branches, n_prosody=lp.n_branches,
        joint=dict(n_branches=s2["joint_branches"], n_states=s2["joint_states"],
                   backend=s1["backend"], **fit2),
        iohmm=dict(n_states=s2["iohmm_states"], **fit2))
    return models.ModelBundle(
        lambda_g=lg, lambda_p=lp, gamma_gp=gg, iohmm=io, prosody_params=dict(prosody_params or {}),
        fps=float(fps), mean_pose=np.concatenate([angles[i] for i in train_ids]).mean(0).tolist(),
        label_stats=models.label_statistics(lab_g, lg.n_branches))


def make_folds(recordings: Sequence[HeldOutRecording], folds: int, *, stage1: Mapping,
               stage2: Mapping, seed: int = 0, fps: float, train_ids: Sequence[str] = (),
               test_ids: Sequence[str] = (), models: models.ModelBundle | None = None,
               prosody_params: Mapping | None = None) -> list[Fold]:
    """The :class:`~analysis.evaluation.table1.Fold` list for ``folds``, each with its models.

    ``folds=0`` with ``models`` given reuses those (the main run's) instead of retraining.
    """
    by_id = {r.id: r for r in recordings}
    splits = fold_splits(list(by_id), folds, train=train_ids, test=test_ids, seed=seed)
    out = []
    for k, (tr, te) in enumerate(splits):
        if folds == 0 and models is not None:
            bundle = models
        else:
            bundle = train_bundle({i: by_id[i].angles for i in by_id},
                                  {i: by_id[i].prosody for i in by_id}, tr, stage1=stage1,
                                  stage2=stage2, seed=seed, fps=fps, prosody_params=prosody_params)
        out.append(Fold(bundle, [by_id[i] for i in tr], [by_id[i] for i in te], name=f"fold{k}"))
    return out
