# What the numbers an xArm gives back mean. Two separate code spaces (never mix them up):
#
# sdk_return_codes: what an xarm-python-sdk call returns (APIState / UxbusState in xarm-python-sdk 1.18).
#   1 and 2 only say "the controller has an error / a warning"; the controller's own code is then read
#   with get_err_warn_code().
# controller_errors / controller_warnings: the controller's error and warning codes (get_err_warn_code(),
#   the report stream's error byte). The SDK ships the full table (xarm.core.config.x_code); these are
#   the ones a pick-and-place cell meets, in words an operator can act on, and they win over the SDK's titles.
sdk_return_codes:
  0: "ok"
  -1: "not connected to the controller"
  -2: "the arm is not ready (motors not enabled, or state not set)"
  -3: "the SDK raised inside the call (bad argument?)"
  -4: "command not supported by this controller"
  -6: "Cartesian limit reached"
  -7: "joint limit reached"
  -8: "value out of range (the SDK refused it before sending)"
  -9: "emergency stop active"
  1: "the controller has an uncleared error"
  2: "the controller has an uncleared warning"
  3: "no reply from the controller within the timeout"
  4: "reply of the wrong length"
  5: "reply with the wrong transaction number"
  6: "reply with the wrong protocol identifier"
  7: "reply to a different command"
  8: "could not send to the controller"
  9: "the arm is not ready to move (state 4 or 5: stopped, or mode just changed)"
  10: "the controller says the result is invalid or the command failed"
  11: "other error"
  12: "parameter error"
  100: "timed out waiting for the motion to finish"
controller_errors:
  1: "emergency stop button pressed"
  10: "servo motor error"
  11: "servo motor 1 error"
  19: "end-effector communication error"
  21: "kinematics error"
  22: "self-collision: the arm was about to hit itself"
  23: "joint angle exceeds its limit"
  24: "speed exceeds the limit"
  25: "planning error"
  31: "collision: abnormal motor current (the arm hit something)"
  33: "the controller's motion command buffer overflowed"
  35: "safety boundary: the TCP reached the reduced-mode boundary (fence)"
  38: "abnormal joint angle"
  40: "no inverse-kinematics solution"
  60: "linear speed exceeds the limit"
warnings:
  11: "command buffer full"
  12: "command parameter error"
  13: "the command is not supported"
  14: "the arm is not ready to move"
