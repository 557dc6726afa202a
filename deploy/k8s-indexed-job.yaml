# The per-sequence work of ba2det as a Kubernetes indexed Job (one pod per shard), then the rest of the run.
#
#   kubectl apply -f deploy/k8s-indexed-job.yaml -l part=shards   # the shards (8: completions = parallelism = 8)
#   kubectl wait --for=condition=complete job/ba2det-gba-shards --timeout=24h
#   kubectl apply -f deploy/k8s-indexed-job.yaml -l part=final    # then the rest of the run, once
#
# Pod I (JOB_COMPLETION_INDEX, 0 … completions-1) runs `ba2det-train --stage gba --shard I/N`: the
# reconstructions of the sequences at positions ≡ I mod N, written into RUN/reconstruction/ on the shared volume.
# The second Job runs `--stage all` once after every shard: it finds every reconstruction cached and writes exactly
# the labels of a single-machine run, then trains the detector. Keep SHARDS equal to `completions`.
# The image is any image holding the release binaries in /opt/ba2det/bin and the configs in /opt/ba2det/configs
# (e.g. built FROM rust:1.95 with `cargo build --release --workspace --locked`); the volume claim `ba2det-data`
# (ReadWriteMany) holds the dataset under /data and the run folder under /data/runs.
apiVersion: batch/v1
kind: Job
metadata:
  name: ba2det-gba-shards
  labels:
    app: ba2det
    part: shards
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 1
  template:
    metadata:
      labels:
        app: ba2det
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: ba2det:latest
          env:
            - name: SHARDS
              value: "8"
            - name: RAYON_NUM_THREADS
              value: "4"
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec /opt/ba2det/bin/ba2det-train --stage gba
              --shard "${JOB_COMPLETION_INDEX}/${SHARDS}"
              --config /opt/ba2det/configs/ba2det_kitti.toml
              --data /data/kitti/tracking --run /data/runs/kitti
          resources:
            requests: {cpu: "4", memory: 8Gi}
            limits: {cpu: "4", memory: 16Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: ba2det-data
---
apiVersion: batch/v1
kind: Job
metadata:
  name: ba2det-all
  labels:
    app: ba2det
    part: final
spec:
  backoffLimit: 0
  template:
    metadata:
      labels:
        app: ba2det
    spec:
      restartPolicy: Never
      containers:
        - name: all
          image: ba2det:latest
          env:
            - name: RAYON_NUM_THREADS
              value: "4"
          command: ["/opt/ba2det/bin/ba2det-train"]
          args: ["--stage", "all", "--config", "/opt/ba2det/configs/ba2det_kitti.toml",
                 "--data", "/data/kitti/tracking", "--run", "/data/runs/kitti"]
          resources:
            requests: {cpu: "4", memory: 8Gi}
            limits: {cpu: "4", memory: 16Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: ba2det-data
