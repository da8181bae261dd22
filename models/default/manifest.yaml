format: gesture-agent/recognition-model
format_version: 1
classes:
- 0
- 1
- 2
- 3
- 4
- 5
n_features: 20
hyperparameters:
  n_clusters: 60
  n_states: 10
  topology: left-right
  n_restarts: 2
  kmeans_n_init: 4
  max_iter: 100
  tol: 0.0001
  emission_pseudocount: 0.5
  transition_pseudocount: 0.5
  standardize: true
  seed: 0
provenance:
  dataset_id: workcell-7
  dataset_sha256: baefad9ff7b5500aa5129023656e67e26e564c1ee50520e606dae64fa1c1d252
  training_config:
    configuration: best
    spec:
      feature_set: normalised+velocity
      n_clusters: 60
      n_states: 10
      topology: left-right
      standardize: true
    seed: 0
    n_restarts: 2
    command: python tools/train_offline.py --data data/workcell-7 --out models/default
    selection:
    - spec:
        feature_set: paper
        n_clusters: 30
        n_states: 6
        topology: ergodic
        standardize: true
      inner_accuracy: 0.9261811023622047
    - spec:
        feature_set: normalised
        n_clusters: 30
        n_states: 6
        topology: ergodic
        standardize: true
      inner_accuracy: 0.8976377952755905
    - spec:
        feature_set: normalised+velocity
        n_clusters: 40
        n_states: 6
        topology: left-right
        standardize: true
      inner_accuracy: 0.9724409448818898
    - spec:
        feature_set: paper+velocity
        n_clusters: 40
        n_states: 6
        topology: left-right
        standardize: true
      inner_accuracy: 0.9812992125984252
    - spec:
        feature_set: normalised
        n_clusters: 45
        n_states: 8
        topology: left-right
        standardize: true
      inner_accuracy: 0.9714566929133859
    - spec:
        feature_set: normalised+velocity
        n_clusters: 60
        n_states: 10
        topology: left-right
        standardize: true
      inner_accuracy: 0.9822834645669292
  code_commit: cdc07aa+dirty
  created: '2026-12-13T08:48:54+00:00'
arrays_sha256: 6854294a9371401c78d5550a4faa811d41ff515a6388774d6299f1fdfbbaa376
extras:
  features:
    name: normalised+velocity
    fps: 15.0
  spotting:
    mean_frames:
      '0': 16.23741794310722
      '1': 29.5748031496063
      '2': 29.653543307086615
      '3': 44.86220472440945
      '4': 58.311023622047244
      '5': 36.732283464566926
    null_thresholds:
      '1': -3.5379337227688614
      '2': -2.847171981729361
      '3': -4.183131403175655
      '4': -4.441584260959008
      '5': -5.079314351585504
    segmental:
      classes:
      - 0
      - 1
      - 2
      - 3
      - 4
      - 5
      log_mean:
      - 2.526841053270398
      - 3.379888523919914
      - 3.382379221220946
      - 3.7820073264743264
      - 4.057544103970103
      - 3.5946663825476612
      log_std:
      - 0.5829207609938007
      - 0.12527018633722417
      - 0.11513259161647273
      - 0.2094544380798047
      - 0.12638369427738982
      - 0.12759901379964927
      min_frames:
      - 1
      - 17
      - 18
      - 16
      - 34
      - 22
      max_frames:
      - 142
      - 48
      - 46
      - 113
      - 95
      - 70
      transitions:
      - - 0.02213666987487969
        - 0.12223291626564003
        - 0.24446583253128007
        - 0.24446583253128007
        - 0.24446583253128007
        - 0.12223291626564003
      - - 0.9995002498750625
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
      - - 0.9995002498750625
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
      - - 0.9995002498750625
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
      - - 0.9995002498750625
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
      - - 0.9995002498750625
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
        - 9.995002498750626e-05
      commit_lag_frames: 15
      start_shift_s: -0.1383
      end_shift_s: 0.0485
  fusion:
    paper:
      method: paper
      threshold_keep_per_frame: -.inf
      threshold_switch_per_frame: .inf
      shared_threshold: false
      reject_to: none
    paper_runner_up:
      method: paper
      threshold_keep_per_frame: .inf
      threshold_switch_per_frame: .inf
      shared_threshold: false
      reject_to: runner_up
    naive_bayes:
      method: naive_bayes
      depth_weight: 5.576041128566233
      p_moving_given_gesture:
      - 0.007751937984496124
      - 0.00390625
      - 0.03515625
      - 0.99609375
      - 0.023255813953488372
      smoothing: 1.0
    graded_bayes:
      method: graded_bayes
      depth_weight: 4.876518610185142
      moving_share_threshold: 0.44385552272991335
      p_still_given_gesture:
      - 0.9846153846153847
      - 0.9922178988326849
      - 0.9610894941634242
      - 0.0038910505836575876
      - 0.9692307692307692
      p_brief_motion_given_gesture:
      - 0.007692307692307693
      - 0.0038910505836575876
      - 0.03501945525291829
      - 0.0038910505836575876
      - 0.023076923076923078
      p_sustained_motion_given_gesture:
      - 0.007692307692307693
      - 0.0038910505836575876
      - 0.0038910505836575876
      - 0.9922178988326849
      - 0.007692307692307693
      smoothing: 1.0
    use: graded_bayes
