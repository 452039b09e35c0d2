# Paper Sec. III-E: r = lambda_c N_new - lambda_TV (V_C(t) - V_C(t-1)) + r_const (+ collision).
name: paper
coverage: 1.0       # lambda_c per newly covered pixel
tv: 0.5             # lambda_TV per unit of total variation (a covered pixel's edge counts 1)
const: -0.1         # constant step cost
collision: -10.0    # a step that would leave the UV domain (Jonnarth et al.)
area_weighted: false
scale: sweep        # the whole reward over a fresh full-width step's pixels (about +1 for such a
                    # step on any object); none: the paper's raw pixel units
turn: 0.0           # beyond the paper: cost per radian of heading turn, in the reward's unit
