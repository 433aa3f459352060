# The paper's published results, copied from /work/shared/reference/design-notes.md (which copies the
# paper's Table 3 and the text of its section 7). The experiment prints its own numbers beside these.
#
# Table 3: maximum end-effector tracking error [m] of NRIC, IPID and FFOPID, at no payload and at the
# 4 kg maximum payload. Keys: trajectory name as in config/pantograph.yaml, payload [kg], controller.
source: >-
  Table 3 of the source paper (section 7): "The maximum tracking error for NRIC, IPID and FFOPID at the
  end-effector during no payload and maximum payload"; values in metres.
max_ee_error_m:
  sine_2:
    0.0: {nric: 0.0049, ipid: 0.0013, ffopid: 4.9e-4}
    4.0: {nric: 0.0066, ipid: 0.0021, ffopid: 6.6e-4}
  sine_6:
    0.0: {nric: 0.0046, ipid: 0.0010, ffopid: 4.6e-4}
    4.0: {nric: 0.0048, ipid: 0.0020, ffopid: 6.6e-4}
  sine_20:
    0.0: {nric: 0.0069, ipid: 0.0016, ffopid: 8.1e-4}
    4.0: {nric: 0.0079, ipid: 0.0033, ffopid: 0.0020}
  quintic:
    0.0: {nric: 0.0039, ipid: 0.0014, ffopid: 7.3e-4}
    4.0: {nric: 0.0039, ipid: 0.0023, ffopid: 8.3e-4}
  # Section 7 / Fig. 25: the 25 x 305 mm pick-and-place cycle in 0.5 s, FFOPID with 4 kg: 0.1 mm.
  pick_and_place:
    4.0: {ffopid: 1.0e-4}
# Section 7 / Fig. 26: FFOPID on the 20 rad/s case with Gaussian noise of variance 1e-9 m^2 on the
# measured slider positions. The paper gives no number, only that the errors stay small and the
# control force grows.
noise:
  trajectory: sine_20
  position_variance_m2: 1.0e-9
