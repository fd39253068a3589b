# State estimate of the LSTM engine model after measurement `cycle`.
std_msgs/Header header
uint32 cycle
float64[] x                     # [h1, h2, c1, c2]: 104 values at the paper's sizes
float64 torque_pred_nm          # one-step predicted outputs for this cycle
float64 p_man_pred_pa
float64 nox_pred_ppm
float64 torque_bias_nm          # filtered measured - predicted, for offset-free MPC
float64 p_man_bias_pa
float64 nox_bias_ppm
bool refused                    # the measurement was refused (e.g. NaN); x is the previous state
bool initialized                # the estimator (re)initialised at this cycle
string reason
