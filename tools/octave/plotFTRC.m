function plotFTRC(args)
% PLOTFTRC  Draws nothing.  FTRC.m (jusevitch/FTRC) ends with plotFTRC(outstruct); the comparison only
% records what FTRC returns, so this file shadows the authors' plotFTRC.m on the Octave path
% (scripts/octave_compare.py puts this folder first) and octave-cli needs no graphics.
end
