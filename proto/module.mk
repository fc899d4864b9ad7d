# proto/: LCM message sources. Generated C and Java go below $(B)/gen.
