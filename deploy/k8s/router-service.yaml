# The router's address for every client in the namespace: tls/router:7447 (router.crt carries
# router, router.suspension-opt, router.suspension-opt.svc and its .cluster.local name).
apiVersion: v1
kind: Service
metadata:
  name: router
  labels:
    app.kubernetes.io/name: router
    app.kubernetes.io/part-of: suspension-opt
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: router
    app.kubernetes.io/part-of: suspension-opt
  ports:
    - name: zenoh-tls
      port: 7447
      targetPort: zenoh-tls
      protocol: TCP
