# The shared volume every shard pod and the merge pod mount at /results (docs/scale-out.md).
# ReadWriteMany: the shards run on several nodes at once, so the storage class must be a
# shared filesystem (NFS, CephFS, a cloud file service); a ReadWriteOnce block volume will not
# do. Not run here: no Kubernetes cluster was available where this was written.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: cbfly-results
spec:
  accessModes: ["ReadWriteMany"]
  # storageClassName: nfs-client   # your cluster's shared-filesystem class
  resources:
    requests:
      storage: 5Gi
