function y = randsample(n, k)
% RANDSAMPLE  k distinct integers of 1..n, uniformly at random, as a column: MATLAB's randsample(n, k)
% (without replacement), which FTRC.m uses to pick the misbehaving agents.  Octave has it only in the
% statistics package, so this folder provides it (first on the path: it is used even where that
% package is installed).  It draws from Octave's uniform generator, the one rng('shuffle') seeds.
  y = randperm(n, k)';
end
