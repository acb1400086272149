# A sharded `ssgrasp collect` as a Kubernetes Indexed Job, then `ssgrasp merge`.
#
# Pod I of the Indexed Job collects shard I/4 (`--shard auto/4` reads JOB_COMPLETION_INDEX) into
# /data/shard-I on a shared volume; the merge Job joins /data/shard-* into /data/dataset.
# Kubernetes has no dependency between Jobs, so apply the merge after the collection completed:
#
#   kubectl apply -f deploy/k8s/collect-job.yaml -l ssgrasp/step=collect   # volume + Indexed Job
#   kubectl wait --for=condition=complete --timeout=24h job/ssgrasp-collect
#   kubectl apply -f deploy/k8s/collect-job.yaml -l ssgrasp/step=merge     # the merge Job
#
# To change the number of shards, change `completions`, `parallelism` and `auto/4` together
# (`ssgrasp collect` refuses an index that is not below the 4 of `auto/4`, and `merge` refuses
# a missing shard). A pod that fails, is evicted or whose node goes away is started again with
# the same index (up to backoffLimit) and continues its shard: `--resume` is always given (on a
# folder without a dataset it starts one), and a resumed shard ends with the same samples as an
# uninterrupted one. The image is any image holding the binary at /usr/local/bin/ssgrasp, e.g.
# `deploy/k8s/Dockerfile`. The volume must be ReadWriteMany when pods may land on different nodes.
#
# Not run on a cluster by the tests: deploy/slurm/test_cluster.sh only checks that this file
# parses and that its Jobs have the fields above.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: ssgrasp-data
  labels:
    ssgrasp/step: collect
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 20Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: ssgrasp-collect
  labels:
    ssgrasp/step: collect
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 8
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: collect
          image: ssgrasp:latest
          # The shell expands JOB_COMPLETION_INDEX (set by the Job controller) in the folder name;
          # ssgrasp reads it itself for the shard index.
          command:
            - /bin/sh
            - -c
            - >-
              exec ssgrasp collect --shard auto/4 --resume
              --out /data/shard-$JOB_COMPLETION_INDEX
              --samples 20000 --seed 0
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: ssgrasp-data
---
apiVersion: batch/v1
kind: Job
metadata:
  name: ssgrasp-merge
  labels:
    ssgrasp/step: merge
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: ssgrasp:latest
          command:
            - /bin/sh
            - -c
            - exec ssgrasp merge --out /data/dataset /data/shard-*
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: ssgrasp-data
