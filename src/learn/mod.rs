//! Grasp-quality classifiers (PointNet, PointNet++, GPD) in burn: training, evaluation, inference.
