# calibrate's target: the features of the extracted data set (data=...). The default data set is
# the scenario's own recording: the parameter-recovery check.
kind: extraction
name: ${data.name}
