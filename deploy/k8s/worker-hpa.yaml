# Scales the workers on CPU: a run keeps every worker busy, so during a run this grows the
# Deployment towards maxReplicas, and after it (idle workers) shrinks it back. Needs the metrics
# server. A worker removed mid-run costs only its lease; the front is the same.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: worker
  labels:
    app.kubernetes.io/name: worker
    app.kubernetes.io/part-of: suspension-opt
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: worker
  minReplicas: 2
  maxReplicas: 16
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
