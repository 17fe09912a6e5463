# Design from the paper (source: paper).
name: paper_2unit
design: '[2//3;4//6]'
source: paper
note: "Fig. 2b of the main text; four states, reaching s^{01} needs rise above p+_4 then fall below p-_2"
