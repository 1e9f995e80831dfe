#!/usr/bin/env bash
# Regenerates docs/calibration.md: every sweep, figure and number in it (about 6 minutes on
# 2 cores with a warm numba cache). Each sweep resumes, so a re-run computes only what is missing.
set -euo pipefail
cd "$(dirname "$0")"
S="flexjoint sweep --quiet"
Q="[[1,0],[0,1]],[[10,0],[0,1]],[[30,0],[0,1]],[[100,0],[0,1]]"

# 1. stability and MISE over K x J, everything else as in the scenarios (r = 0.04, B = 1e-3, Q = I)
for s in sim1 sim2; do
  $S paper-$s --out runs/$s-KJ --grid "drive.K=geomspace(3e3,1e6,11)" --grid "drive.J=geomspace(5e-5,5e-3,9)"
done
# 2. the four drive values together: K x J x r x B
for s in sim1 sim2; do
  $S paper-$s --out runs/$s-drive --grid "drive.K=geomspace(1e4,1e6,5)" --grid "drive.J=geomspace(1e-4,4e-3,4)" \
     --grid "drive.r=0.01,0.02,0.04,0.08" --grid "drive.B=1e-4,1e-3,1e-2"
done
# 3. the unstated design choices: Q and the fuzzy input scaling of each adaptive part
$S paper-sim1 --out runs/sim1-design --set drive.J=1.17e-3 --set drive.r=0.02 --set drive.B=1e-3 \
   --grid "drive.K=3.16e4,1e5,3.16e5,1e6" --grid "controller.compensator_scale.x=1,10,100" \
   --grid "controller.compensator_scale.dx=1,10,100" --grid "controller.Q=[[1,0],[0,1]],[[10,0],[0,1]],[[100,0],[0,1]]"
$S paper-sim2 --out runs/sim2-design --set drive.J=1.17e-3 --set drive.r=0.02 --set drive.B=1e-3 \
   --grid "drive.K=3.16e4,1e5,3.16e5,1e6" --grid "controller.dafc_scale.x=1,10,100" \
   --grid "controller.dafc_scale.dx=1,10,100" --grid "controller.Q=[[1,0],[0,1]],[[10,0],[0,1]],[[100,0],[0,1]]"
# 4. where both scenarios are stable: K in {5e5, 1e6}, finer J, r and Q
$S paper-sim1 --out runs/sim1-fine --set drive.B=1e-3 --grid "drive.K=5e5,1e6" --grid "drive.J=1.17e-3,2e-3,4e-3" \
   --grid "drive.r=0.01,0.0125,0.015,0.0175,0.02" --grid "controller.Q=$Q,[[300,0],[0,1]]"
$S paper-sim2 --out runs/sim2-fine --set drive.B=1e-3 --grid "drive.K=5e5,1e6" --grid "drive.J=1.17e-3,2e-3,4e-3" \
   --grid "drive.r=0.01,0.0125,0.015,0.0175,0.02" --grid "controller.Q=$Q"
# 5. one Q for both controllers, at K = 1e6
for s in sim1 sim2; do
  $S paper-$s --out runs/$s-commonQ --set drive.B=1e-3 --set drive.K=1e6 --grid "drive.J=1.17e-3,2e-3,3e-3" \
     --grid "drive.r=0.0125,0.015" --grid "controller.Q=[[30,0],[0,1]],[[40,0],[0,1]],[[50,0],[0,1]],[[60,0],[0,1]],[[70,0],[0,1]],[[100,0],[0,1]],[[30,0],[0,10]],[[50,0],[0,10]],[[100,0],[0,10]]"
done
# 6. initial conditions at the best set of stage 4: pre-loaded springs; initial weights of the DAFC (y0)
#    and of the compensator (f0) that put r G(0), the motor torque that holds gravity, on every rule
C="--set drive.K=1e6 --set drive.J=2e-3 --set drive.r=0.015 --set drive.B=1e-3"
HOLD="[[0,0,0,0,0,0,0,0,0],[2.3183,2.3183,2.3183,2.3183,2.3183,2.3183,2.3183,2.3183,2.3183],[0.42047,0.42047,0.42047,0.42047,0.42047,0.42047,0.42047,0.42047,0.42047]]"
$S paper-sim1 --out runs/sim1-initial $C --set "controller.Q=[[100,0],[0,1]]" --grid "initial.preload=false,true" \
   --grid "controller.f0=0,$HOLD"
$S paper-sim2 --out runs/sim2-initial $C --set "controller.Q=[[30,0],[0,1]]" --grid "initial.preload=false,true" \
   --grid "controller.y0=0,$HOLD" --grid "controller.f0=0,$HOLD"
# 7. robustness of that set: every drive value x U(0.95, 1.05), 64 seeded draws per scenario
for s in sim1 sim2; do
  q=$([ $s = sim1 ] && echo "[[100,0],[0,1]]" || echo "[[30,0],[0,1]]")
  $S paper-$s --out runs/$s-robust $C --set "controller.Q=$q" --samples 64 --seed 1 \
     --sample "drive.K=uniform(0.95,1.05)*" --sample "drive.J=uniform(0.95,1.05)*" \
     --sample "drive.r=uniform(0.95,1.05)*" --sample "drive.B=uniform(0.95,1.05)*"
done

# figures
P="flexjoint sweep-plot"
for s in sim1 sim2; do
  $P runs/$s-KJ --x drive.K --y drive.J --metric mise --fig figures/$s-KJ-mise.png > /dev/null
  $P runs/$s-KJ --x drive.K --y drive.J --metric max_abs_torque.2 --fig figures/$s-KJ-torque2.png > /dev/null
  $P runs/$s-drive --x drive.K --y drive.r --metric mise --fig figures/$s-drive-K-r.png > /dev/null
done
$P runs/sim1-fine --x drive.r --metric mise --scale log --fig figures/sim1-fine-r.png > /dev/null
$P runs/sim2-fine --x drive.r --metric mise --scale log --fig figures/sim2-fine-r.png > /dev/null

python report.py > ../calibration.md
