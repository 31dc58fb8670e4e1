# The campaign's shards as one Indexed Job (docs/scale-out.md): completions N pods, each with
# its own index I = $JOB_COMPLETION_INDEX in 0..N-1, flying shard I/N of the campaign into
# /results/shards/I on the shared volume; at most `parallelism` of them at a time. N appears
# twice, in `completions` and in SHARDS: keep the two equal. Apply it, wait for it to complete,
# then apply campaign-merge.yaml. Not run here: no Kubernetes cluster was available where this
# was written.
apiVersion: batch/v1
kind: Job
metadata:
  name: cbfly-smoke-shards
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  # A pod that fails is retried (a node lost, the volume briefly gone), up to 4 times in all.
  backoffLimit: 4
  podFailurePolicy:
    rules:
      # Exit 2 is a usage or campaign-file error: the same on every retry, so the Job fails.
      - action: FailJob
        onExitCodes:
          containerName: shard
          operator: In
          values: [2]
  template:
    spec:
      restartPolicy: Never
      securityContext:
        # The image's user (deploy/Dockerfile), which must be able to write the volume.
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: shard
          image: registry.example.invalid/cbfly-sim:latest
          env:
            - name: SHARDS
              value: "4"
            - name: CAMPAIGN
              value: /opt/cbfly/campaigns/smoke.toml
            - name: JOBS
              value: "2"
          command: ["/bin/sh", "-c"]
          # A shard that finds something exits 3 with its flights written; that is a finished
          # shard, not a failed pod (the merge finds it again and exits 3), so it exits 0 here.
          args:
            - |
              i="$JOB_COMPLETION_INDEX"
              out="/results/shards/$i"
              mkdir -p "$out" && rm -f "$out/flights.json"
              cbfly-sim campaign "$CAMPAIGN" --shard "$i/$SHARDS" --jobs "$JOBS" --out "$out"
              status=$?
              echo "shard $i/$SHARDS: cbfly-sim exit $status"
              if [ "$status" -eq 3 ]; then exit 0; fi
              exit "$status"
          resources:
            # --jobs JOBS threads: ask for as many CPUs.
            requests:
              cpu: "2"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: cbfly-results
