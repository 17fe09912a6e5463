# Design from the paper (source: paper).
name: paper_2unit_s9
design: '[2//3;4\\3]'
source: paper
note: "Fig. S9 (model against a physical prototype)"
