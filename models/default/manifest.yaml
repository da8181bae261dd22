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
    command: python tools/train_offline.py --data data/workcell-7 --out /tmp/model-best
      --config best --jobs 1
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
  code_commit: 02f2420
  created: '2026-12-13T07:36:59+00:00'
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
    use: naive_bayes
