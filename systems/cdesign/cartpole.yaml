# cart-pole with soft walls.
# Transcribed from Extended/controller_design/cartpole/controller.mat of
# github.com/AlpAydinoglu/cdesign (commit 48df82c; Aydinoglu, Preciado & Posa,
# "Stabilization of complementarity systems via contact-aware controllers", T-RO 2021):
# A, B, D, Ec -> E, Fc -> F, the offset (w or c) -> c, and the published controller
# KK, LL -> law.K, law.L (u = K x + L lam). The repository states no licence; see
# docs/lcs.md. The time step, domain and costs are ours (docs/lcs.md).
name: cartpole
lcs:
  A:
  - [0.0, 0.0, 1.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
  - [0.0, 0.9810000000000001, 0.0, 0.0]
  - [0.0, 21.582000000000004, 0.0, 0.0]
  B:
  - [0.0]
  - [0.0]
  - [1.0]
  - [2.0]
  D:
  - [0.0, 0.0]
  - [0.0, 0.0]
  - [0.0, 0.0]
  - [20.0, -20.0]
  E:
  - [-1.0, 0.5, 0.0, 0.0]
  - [1.0, -0.5, 0.0, 0.0]
  F:
  - [0.1, 0.0]
  - [0.0, 0.1]
  c: [0.1, 0.1]
  time_step: 0.01
  discretization: zoh
domain:
  lower: [-0.5, -0.5, -1.0, -1.0]
  upper: [0.5, 0.5, 1.0, 1.0]
costs:
  Q:
  - [0.01, 0.0, 0.0, 0.0]
  - [0.0, 0.01, 0.0, 0.0]
  - [0.0, 0.0, 0.01, 0.0]
  - [0.0, 0.0, 0.0, 0.01]
  R:
  - [0.01]
law:
  K:
  - [1.600433659949915, -39.02974597821401, 1.8847853371800296, -4.987108356077495]
  L:
  - [-12.909522105700301, 12.913673613969927]
