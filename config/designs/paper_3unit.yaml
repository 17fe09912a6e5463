# Design from the paper (source: paper).
name: paper_3unit
design: '[4\\2;3//6;4\\2]'
source: paper
note: "Fig. 4 of the main text; T1 then T2 and the rowing stroke"
