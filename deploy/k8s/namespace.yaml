# The application's namespace; Pod Security admission enforces the "restricted" profile, which
# every pod here meets (non-root uid 10001, no privilege escalation, no capabilities, seccomp).
apiVersion: v1
kind: Namespace
metadata:
  name: suspension-opt
  labels:
    app.kubernetes.io/part-of: suspension-opt
    pod-security.kubernetes.io/enforce: restricted
    pod-security.kubernetes.io/warn: restricted
