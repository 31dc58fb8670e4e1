# The campaign's merge (docs/scale-out.md): one pod that reads /results/shards/0..N-1 on the
# shared volume and writes the merged results.json, flights.json, worst/ and histograms to
# /results. Kubernetes has no dependency between Jobs: apply this only after
# campaign-shards.yaml has completed (kubectl wait --for=condition=complete). Not run here: no
# Kubernetes cluster was available where this was written.
apiVersion: batch/v1
kind: Job
metadata:
  name: cbfly-smoke-merge
spec:
  completions: 1
  backoffLimit: 2
  podFailurePolicy:
    rules:
      # 2: a usage error; 3: the campaign finished and found something (outputs written).
      # Neither changes on a retry, so the Job ends there; the pod's exit code tells them
      # apart (docs/scale-out.md). 1 (a shard missing or unreadable, shards of different
      # campaigns, a write failure) is retried, in case the volume was briefly away.
      - action: FailJob
        onExitCodes:
          containerName: merge
          operator: In
          values: [2, 3]
  template:
    spec:
      restartPolicy: Never
      securityContext:
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: merge
          image: registry.example.invalid/cbfly-sim:latest
          env:
            - name: SHARDS
              value: "4"
          command: ["/bin/sh", "-c"]
          # The shard directories are named one by one (0..N-1), not globbed, so a missing
          # shard is an error of the merge rather than a smaller campaign.
          args:
            - |
              dirs=""
              i=0
              while [ "$i" -lt "$SHARDS" ]; do dirs="$dirs /results/shards/$i"; i=$((i + 1)); done
              # shellcheck disable=SC2086
              exec cbfly-sim campaign merge $dirs --out /results
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              memory: 1Gi
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: cbfly-results
