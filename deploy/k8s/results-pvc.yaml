# Where the coordinator writes its results (front.csv, front.json, report.md, ...): read them with
# a pod that mounts this claim, or `kubectl cp` from the coordinator's pod while it runs.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: results
  labels:
    app.kubernetes.io/name: coordinator
    app.kubernetes.io/part-of: suspension-opt
spec:
  accessModes:
    - ReadWriteOnce
  resources:
    requests:
      storage: 1Gi
