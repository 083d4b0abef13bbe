# Log a small, deterministic sample of trials (spread over subjects and tasks).
enabled: true
trials: sample
sample_size: 4
