# Only this application's pods (labelled app.kubernetes.io/part-of: suspension-opt, in this
# namespace) reach the router, and only on its Zenoh port. Mutual TLS and the router's roles still
# decide what each of them may do (README, "Security"). To let workers outside the cluster in,
# expose the Service and add their addresses here as an ipBlock.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: router
  labels:
    app.kubernetes.io/name: router
    app.kubernetes.io/part-of: suspension-opt
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: router
      app.kubernetes.io/part-of: suspension-opt
  policyTypes:
    - Ingress
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/part-of: suspension-opt
      ports:
        - port: 7447
          protocol: TCP
