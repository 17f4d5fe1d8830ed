# calibrate's target: the paper's site (`lcew-calibrate target=paper`) — Table 1's shares
# (§3.2: 56.2 / 36.7 / 7.1 %) and the vehicles leaving the segment in 15 min of its 5 % row
# (Table 3: 410 without warnings, at the real demand). Fig. 12's speed-density values are
# not given in the text, so they are no target.
kind: paper
name: paper_site
throughput_per_15min: 410.0
table1: {direct: 0.562, indirect_forward: 0.367, indirect_rear: 0.071}
# The composition each step's trials run at (scenario.demand.lc_share; a step not named: the
# scenario's own, free lane changes). The 410 vehicles are the 5 % row's: its demand's LC share
# (ramp merges plus mainline drivers asked to change, 5 % of all); Table 1 is of the site's
# free traffic. The calibrated scenario keeps the free composition; simulate sets the row's.
lc_share: {traffic: 0.05}
