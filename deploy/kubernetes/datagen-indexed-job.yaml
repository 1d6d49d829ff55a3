# Generate a large counting dataset as a Kubernetes Indexed Job: task i renders slice i
# (episodes with id % NUM_SHARDS == i) and publishes it to object storage; a second Job merges
# the slices straight from their URLs and publishes the dataset.
#
#   kubectl apply -f deploy/kubernetes/datagen-indexed-job.yaml
#   kubectl wait --for=condition=complete job/phasebench-datagen --timeout=24h
#   kubectl apply -f deploy/kubernetes/datagen-merge-job.yaml
#
# Every task uses the same arguments but --shard-index: slices merge byte-identically to one
# run. A task that fails is retried (backoffLimitPerIndex) and resumes its staged episodes only
# if its volume survived; otherwise it regenerates the slice (same seed: same bytes).
# Credentials: AWS_* from the `phasebench-s3` secret (any S3-compatible store; set
# AWS_ENDPOINT for MinIO/Ceph). Replace the image and bucket.
apiVersion: batch/v1
kind: Job
metadata:
  name: phasebench-datagen
spec:
  completionMode: Indexed
  completions: 16          # = NUM_SHARDS
  parallelism: 16
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: datagen
          image: ghcr.io/phasebench/phasebench:0.1.0
          envFrom:
            - secretRef:
                name: phasebench-s3
          env:
            - name: NUM_SHARDS
              value: "16"
            - name: BUCKET
              value: s3://my-bucket/phasebench/jobs/counting-10k
          command: ["/bin/sh", "-ec"]
          args:
            - |
              i=$JOB_COMPLETION_INDEX
              [ -f /work/slice/.staging/slice.json ] ||
                phasebench datagen --task counting --episodes 10000 --resolution 96 --seed 0 \
                  --shard-index "$i" --num-shards "$NUM_SHARDS" --out /work/slice --resume
              phasebench dataset publish /work/slice "$BUCKET/slice-$i"
          resources:
            requests: {cpu: "2", memory: 4Gi}
          volumeMounts:
            - {name: work, mountPath: /work}
      volumes:
        - name: work
          emptyDir: {}
