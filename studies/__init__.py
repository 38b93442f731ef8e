"""The paper's studies: the scenario matrix and its data set, detection scored against the
fault ledger, the detection figures, Table 4 by 5x2 cross-validation, training on some data
sets and testing on others, saved models. The only package that both runs the testbed
(`scenarios`) and uses the offline diagnosis methods (`diagnosis`)."""
