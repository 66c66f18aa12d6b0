# Exercises at the end of each notebook: "change this, predict, rerun".
# Each one is a papermill parameter change of that notebook (`set`), runnable as
#   python -m analysis run --manifest demo --out runs/ex --smoke --set KEY=VALUE
# or by editing the notebook's parameters cell. `figure` is the file (under the run directory)
# that answers it; the answers are in notebooks/solutions/<notebook>.md.
# The "Exercises" cell at the end of each notebook is rendered from this file
# (analysis.workflow.teaching.exercise_markdown); tests/test_teaching.py checks that they agree and runs
# every exercise in smoke mode.
00_corpus:
  - question: >-
      Draw another demo speaker with `seed=1`. Before you run it: which things in the two figures
      will change, and which must stay the same? Compare the figures.
    set: {seed: 1}
    figure: figures/story1_pose.png
  - question: >-
      With `seed=2`, find a stretch where the head is *still*. Which prosody pattern is shaded
      under it in the waveform figure, and why does the demo speaker pair them?
    set: {seed: 2}
    figure: figures/story1_waveform.png
01_prosody_features:
  - question: >-
      Set `lowpass_hz=15.0`. Predict what happens to ΔP in the bottom panel, then check. Why does
      the paper low-pass the pitch before it is differenced?
    set: {lowpass_hz: 15.0}
    figure: figures/prosody_story1.png
  - question: >-
      Set `silence_threshold_db=10.0` (a stricter notion of speech). How does the shaded active
      speech change, and what do the frames that are no longer active hold instead?
    set: {silence_threshold_db: 10.0}
    figure: figures/prosody_story1.png
01b_head_tracking:
  - question: >-
      Set `video_width=320, video_height=240`: the same head, filmed at half the resolution. Predict
      how the tracker's error (MAE per angle) changes against the still-head control, then check
      the error figure and `tracking_summary.json`. What does a pixel now stand for?
    set: {video_width: 320, video_height: 240}
    figure: figures/tracking_error_story4.png
  - question: >-
      Track a training recording instead of the test story (`recording="story1"`). Is the error
      the same for another motion? Which gestures are hardest to track, and why?
    set: {recording: story1}
    figure: figures/tracking_error_story1.png
02_stage1_patterns:
  - question: >-
      Set `gesture_states=3`. Every branch of Λ_g is now a left-to-right chain of 3 states, so a
      branch can be passed in 3 frames (0.1 s). What happens to the recovered patterns and to the
      agreement with the planted gestures, and why?
    set: {gesture_states: 3}
    figure: figures/stage1_branch_means.png
  - question: >-
      Set `gesture_branches=3`: fewer branches than the demo speaker's 5 gestures. Which gestures
      share a branch? Look at the branch means.
    set: {gesture_branches: 3}
    figure: figures/stage1_branch_means.png
  - question: >-
      Set `covariance="diag"`. The angles of a gesture move together (a nod is pitch with its
      derivative); what does a diagonal covariance lose, and does the agreement show it?
    set: {covariance: diag}
    figure: figures/stage1_segments_story1.png
03_stage2_joint:
  - question: >-
      Set `joint_branches=3` (the demo speaker has 6 joint patterns). What does the right panel
      show now: which label pairs does each branch carry?
    set: {joint_branches: 3}
    figure: figures/stage2_joint_patterns.png
  - question: >-
      Set `joint_states=1`: each branch is a single state, so Γ_gp keeps which label pairs
      co-occur but not in which order. Compare its planted-pattern agreement with the default's.
    set: {joint_states: 1}
    figure: figures/stage2_joint_patterns.png
04_synthesis:
  - question: >-
      Set `method="mlpg"`: the smooth maximum-likelihood trajectory instead of samples. Predict the
      natural-variation figure before you look, then explain it.
    set: {method: mlpg}
    figure: figures/synthesis_variations.png
  - question: >-
      Set `n_variations=6`. Which parts of the motion are the same in every draw, and which vary?
      What decides each?
    set: {n_variations: 6}
    figure: figures/synthesis_variations.png
05_evaluation:
  - question: >-
      Set `method="mlpg"`. Which systems improve on ε_e? If a system that did not beat
      `mean_pose` in the default run now does (or one that did no longer does), what changed;
      if none changes side, what does that tell you about the metric?
    set: {method: mlpg}
    figure: figures/evaluation_systems.png
  - question: >-
      Set `n_draws=2`. How much do the means move compared with the default 10 draws? How many
      draws would you trust for a difference of 0.1°?
    set: {n_draws: 2}
    figure: figures/evaluation_systems.png
05b_beyond:
  - question: >-
      Set `positions=true`: Γ_gp_lag's prosody symbols also say where in their segment a frame
      is. Predict whether that helps `joint_hmm_lag` against its shifted control on the held-out
      story, then compare the paired differences with the default's.
    set: {positions: true}
    figure: figures/beyond_differences.png
  - question: >-
      Set `block_s=1.0`: the block bootstrap resamples 1-s blocks instead of 5-s ones. Predict
      what happens to the intervals of `V − V_shifted`, and whether a variant should now be said
      to "use the speech". Which block length is honest, and why?
    set: {block_s: 1.0}
    figure: figures/beyond_differences.png
06_ab_test:
  - question: >-
      Set `seed=1`: new answer sheets and a new simulated panel with the same planted
      preferences (the paper's Table 2). Before you run it: how close will the means come to
      the planted −0.23 / −0.83 / −0.56? Compare the two runs' means and intervals.
    set: {seed: 1}
    figure: figures/abtest_simulated_scores.png
  - question: >-
      Set `n_subjects=12` (smoke mode otherwise asks 3 listeners). Predict how much narrower the
      95 % intervals get, then check: does any comparison now exclude 0?
    set: {n_subjects: 12}
    figure: figures/abtest_simulated_scores.png
07_sweeps:
  - question: >-
      Set `n_seeds=3`. How wide are the bands at each training size? Is `joint_hmm` below
      `random_labels` on average, and in how many cells does the paired difference
      `joint_hmm − random_labels` (each cell's Table 1) have an interval below 0? (Two bands that
      overlap, or not, are no test.)
    set: {n_seeds: 3}
    figure: figures/learning_curve_euclidean.png
  - question: >-
      Set `smoke_minutes="0.1,0.25,0.5"`. With 6 s of training speech, what happens to Stage-I
      recovery on the test story, and why?
    set: {smoke_minutes: "0.1,0.25,0.5"}
    figure: figures/learning_curve_recovery.png
