# The final step of deploy/kubernetes/datagen-indexed-job.yaml: merge the 16 published slices
# (fetched and verified from their URLs) into one dataset and publish it under an immutable
# revision; the `latest` tag moves to it.
apiVersion: batch/v1
kind: Job
metadata:
  name: phasebench-datagen-merge
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: ghcr.io/phasebench/phasebench:0.1.0
          envFrom:
            - secretRef:
                name: phasebench-s3
          env:
            - {name: NUM_SHARDS, value: "16"}
            - {name: BUCKET, value: s3://my-bucket/phasebench/jobs/counting-10k}
            - {name: PUBLISH, value: s3://my-bucket/phasebench/datasets/counting-96px}
            - {name: PHASEBENCH_CACHE, value: /work/cache}
          command: ["/bin/sh", "-ec"]
          args:
            - |
              slices=""
              for i in $(seq 0 $((NUM_SHARDS - 1))); do slices="$slices $BUCKET/slice-$i"; done
              phasebench dataset merge $slices --out /work/merged
              phasebench dataset validate /work/merged
              phasebench dataset publish /work/merged "$PUBLISH" --revision v1
          resources:
            requests: {cpu: "2", memory: 8Gi}
          volumeMounts:
            - {name: work, mountPath: /work}
      volumes:
        - name: work
          emptyDir: {}
