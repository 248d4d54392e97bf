"""Ready-made diagrams: one module per dissertation experiment.

Each module builds its Diagram from ``dnnism_drake`` blocks and defines an
:class:`dnnism_drake.experiments.Experiment`. ``EXPERIMENTS`` maps the command-line name
to ``"module:attribute"`` and a one-line summary (kept here so that ``dnnism-drake list``
imports nothing heavy).
"""

EXPERIMENTS: dict[str, tuple[str, str]] = {
    "duffing-smc": ("dnnism_drake.diagrams.duffing_smc:EXPERIMENT", "§5.5.1 / Fig. 5.4: conventional SMC u = −ρ sign(σ) on the Duffing oscillator, ρ ∈ {0.15, 0.25, 0.5, 0.75}"),
    "duffing-dnn-ism": ("dnnism_drake.diagrams.duffing_dnn_ism:EXPERIMENT", "§5.5.1 / Fig. 5.3: two-phase DNN-ISM on the Duffing oscillator, set-point jump at 20 s, 40 s at 1e-4 s"),
    "panda-dnn-ism": ("dnnism_drake.diagrams.panda_dnn_ism:EXPERIMENT", "§5.5.2 / Figs. 5.5-5.7: DNN-ISM on the simulated Panda, 15 s at 1e-4 s"),
    "panda-hardware-emulation": ("dnnism_drake.diagrams.panda_hardware_emulation:EXPERIMENT", "§5.6 / Figs. 5.8-5.9: real-robot emulation, 800 Hz ZOH, filtered u_r, effort limits, 60 s"),
    "dnn-timing": ("dnnism_drake.diagrams.dnn_timing:EXPERIMENT", "§5.4.1 / Fig. 5.2: update time of deep 8x18 vs shallow 1x64 nets, explicit Λ vs backprop"),
    "panda-model-mismatch": ("dnnism_drake.diagrams.panda_model_mismatch:EXPERIMENT", "beyond the thesis: Drake IDC with exact / wrong model, model-based ISM (S0) with the wrong model, DNN-ISM, on a mismatched Panda"),
    "duffing-mpc-ism": ("dnnism_drake.diagrams.duffing_mpc_ism:EXPERIMENT", "§6.2.3 / Figs. 6.5-6.6: DNN-based MPC with ISM on the Duffing oscillator, X and U boxes, 30 s at 1e-4 s (R4 does not reproduce: see the module notes)"),
    "panda-planar-constrained": ("dnnism_drake.diagrams.panda_planar_constrained:EXPERIMENT", "§6.1.4 / Fig. 6.2: DNN-ISM with time-varying box avoidance (scheme A) on the planar Panda, 20 s at 1e-4 s"),
    "tank-cbf-qp": ("dnnism_drake.diagrams.tank_cbf_qp:EXPERIMENT", "§6.3.4 / Figs. 6.8-6.10: barrier-Lyapunov DNN-ISM with the CLF/CBF-QP on the double tank, both ξ readings (P17), 1.5 s at 5e-4 s"),
    "panda-joint-limit-cbf": ("dnnism_drake.diagrams.panda_joint_limit_cbf:EXPERIMENT", "beyond Ch. 6: the 7-DoF Panda under the ISM (oracle model) with the generic CBF safety filter on u_n, q* pushed 0.2 rad past the joint-4/6 limits, 15 s at 1e-4 s"),
    "duffing-uio": ("dnnism_drake.diagrams.duffing_uio:EXPERIMENT", "§7.4 / Fig. 7.2: ISM and DNN-ISM unknown-input observers (readings A, B, D of (7.8)) estimating an actuator fault on the Duffing oscillator, 20 s at 1e-4 s"),
    "duffing-smc-family": ("dnnism_drake.diagrams.duffing_smc_family:EXPERIMENT", "beyond the thesis: relay, boundary-layer and super-twisting SMC (L = ρ = 0.25) vs DNN-ISM on the §5.5.1 Duffing set-up, 20 s at 1e-4 s"),
    "panda-fd-fe3": ("dnnism_drake.diagrams.panda_fd_fe3:EXPERIMENT", "§8.4 / Fig. 8.4 / Table 8.2: FE3 acceleration faults on Panda joints 1, 3, 4, 6, bank of SOSM UIOs (π with α raised, π with α = 100, no-π), 5 s at 1 ms"),
    "panda-fd-fe4": ("dnnism_drake.diagrams.panda_fd_fe4:EXPERIMENT", "§8.4 / Fig. 8.5 / Table 8.3: FE4 constant sensor faults on Panda joints 2 and 6, DRL sensor-fault estimator with correction (8.19) and the SOSM UIO bank, 5 s at 1 ms"),
    "panda-fd-fe5": ("dnnism_drake.diagrams.panda_fd_fe5:EXPERIMENT", "§8.4 / Fig. 8.6 / Table 8.4: FE5 mixed faults on the Panda (sensor + acceleration on joint 1, acceleration on joint 7), DRL estimator and SOSM UIO bank (π with α raised, π with α = 100, no-π), 5 s at 1 ms"),
    "train-sensor-fault-agent": ("dnnism_drake.diagrams.train_sensor_fault_agent:EXPERIMENT", "§8.3.1 / Alg. 3 / Fig. 8.3: TD3 (stable-baselines3) training of the DRL sensor-fault estimator over a Drake trajectory bank, with a supervised baseline; short by default (--set td3.total_timesteps=800000 for the committed actor)"),
    "panda-handover": ("dnnism_drake.diagrams.panda_handover:EXPERIMENT", "§9.3 / Fig. 9.4: ergonomic handover of 4 objects (up to 1.5 kg) with the adaptive DNN-ISM of Thm 9.1, IMU hand orientation, integrated Jacobian-transpose reference, payload changes at grasp, 90 s at 1 ms"),
    "panda-handover-literal": ("dnnism_drake.diagrams.panda_handover_literal:EXPERIMENT", "spec-ch9 A8: the literal reference (9.13) at the measured q (kappa = 0.6), no object, 40 s at 1 ms: why the 90-s scenario uses the integrated reading"),
    "handover-point-optimizer": ("dnnism_drake.diagrams.handover_point_optimizer:EXPERIMENT", "[EXTENSION] spec-ch9 §5.10: ergonomic handover point p_h* from a RULA-like right-arm cost (MathematicalProgram, IPOPT/SNOPT restarts) vs the fixed p_h* of Assumption 9.2, Panda TCP IK check"),
    "panda-collision-avoidance": ("dnnism_drake.diagrams.panda_collision_avoidance:EXPERIMENT", "§10.3-§10.4 / Figs. 10.9-10.10: RGB-D collision avoidance around a scripted human (scenarios (a)-(d)), camera at 30 Hz (320x240, Kinect noise), obstacle set (10.8), potential field (10.10)-(10.14), ISM, 40 s"),
    "calibrate-camera": ("dnnism_drake.diagrams.calibrate_camera:EXPERIMENT", "§10.2 / Fig. 10.8 / spec-ch10 E1: markerless camera-to-robot calibration (detector box -> LT_z, encoder -> LT_R with voting, ICP on the twin) over 10 seeded camera poses, tiers T0 oracle, T1 classical, T2 the project's CNNs; robustness with a person and with depth noise"),
    "train-calibration-networks": ("dnnism_drake.diagrams.train_calibration_networks:EXPERIMENT", "§10.2.1-§10.2.2 / spec-ch10 §5.4 T2: trains the YOLO-style robot detector and the CDA encoder (torch CPU) on Drake renders, builds the T2 lookup tables; short by default (full sizes by --set)"),
    "panda-learning-study": ("dnnism_drake.diagrams.panda_learning_study:EXPERIMENT", "beyond the thesis: DNN-ISM model error against the truth vs the length of phase 1 (Panda)"),
    "panda-station": ("dnnism_drake.diagrams.panda_station:EXPERIMENT", "App. C / Ch. 10 §10.4: Panda held at q_ready by Drake's IDC, RGB-D frame with a human in view, Meshcat replay, FK vs DH check"),
    "panda-tracking": ("dnnism_drake.diagrams.panda_tracking:EXPERIMENT", "one Panda tracking run (the §5.5.2 q*(t), h(t)) under an unknown payload: DNN-ISM, model-based ISM (S0) fed the nominal model, or computed torque; the cell of panda-robustness"),
    "panda-robustness": ("dnnism_drake.diagrams.panda_robustness:EXPERIMENT", "beyond the thesis: robustness maps (sweep) of the Panda DNN-ISM, the model-based ISM and computed torque over unknown payload x disturbance scale, 5 weight seeds"),
    "duffing-robustness": ("dnnism_drake.diagrams.duffing_robustness:EXPERIMENT", "beyond the thesis: robustness maps (sweep) of the Duffing DNN-ISM (§5.5.1) over damping eta x disturbance amplitude x initial state"),
    "panda-soak": ("dnnism_drake.diagrams.panda_soak:EXPERIMENT", "beyond the thesis: one simulated hour of the Panda DNN-ISM at 1 kHz: weights in their balls, bounded sigma, flat memory, constant wall time per minute"),
}
