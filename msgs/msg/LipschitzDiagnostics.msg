# The Lipschitz diagnostics of one evaluation of the clean actor (paper sections "Diagnosing
# C-validity" and "Towards fulfilling the premise"; docs/method.md "Diagnostics"), one message per
# evaluation, for a diagnostics topic. Plain named numbers, so that Foxglove and PlotJuggler
# plot each field directly.
#
# The statistics are over the evaluation pairs (s, a = mu(s)): every 10th step of the
# evaluation episodes, raw (un-normalised) state and action, the coordinates D sees.
# NaN marks a quantity that was not measured: G, H, the bound and gamma_sq_c without a
# forward model; kappa without PURPLE.

std_msgs/Header header          # stamp: when the evaluation ended
uint64 env_steps                # training env steps (all workers) when the actor was taken
uint64 iteration                # the training iteration at which the evaluation ran
uint32 pairs                    # how many evaluation pairs the statistics are over
float64 c_validity_mean         # soft C-validity 1_C = exp(-max(0, ||grad D|| - k)^2), mean
float64 c_validity_min          # ... its smallest value
float64 grad_d_norm_mean        # ||grad_{s,a} D(s, a)||, mean (the penalty's norm: of D, or of its logit with penalty.on_logit)
float64 grad_d_norm_max         # ... its largest value
float64 d_expert_mean           # D on the expert pairs (every demonstration pair), mean
float64 d_agent_mean            # D on the evaluation pairs, mean
float64 reward_lipschitz_max    # delta: the largest ||grad_{s,a} r|| (minimax: ||grad D|| / (1 - D))
float64 g_mean                  # G = ||d f_psi(s, a) / d(s, a)||_F, mean (||J^T 1|| with diagnostics.jacobian: sum_proxy)
float64 g_max                   # ... its largest value (A of the bound)
float64 actor_jacobian_mean     # M = ||d mu(s) / ds||_F, mean (same norm choice as G)
float64 actor_jacobian_max      # ... its largest value (B of the bound)
float64 h_mean                  # H = gamma^2 G^2 max(1, M^2), mean
float64 h_max                   # ... its largest value
float64 kappa_mean              # PURPLE's kappa on the training rewards since the last evaluation, mean
float64 kappa_min               # ... its smallest value
float64 q_grad_norm_mean        # ||grad_{s,a} Q_1(s, mu(s))|| (the critic's input gradient), mean
float64 q_grad_norm_max         # ... its largest value
float64 gamma_sq_c              # gamma^2 C with C = A^2 max(1, B^2) (paper, Lemma (b))
float64 q_lipschitz_bound       # Corollary 1: kappa delta / sqrt(1 - gamma^2 C); +inf where the premise fails
bool premise_holds              # gamma^2 C < 1 (false where not measured)
uint32 weight_staleness         # largest learner iterations by which the acting actor of a batch was behind, since the last evaluation; 0 in the single-process trainer
